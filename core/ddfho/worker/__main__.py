"""``python -m ddfho.worker``: the same as ``ddfho worker``."""

import sys

from ddfho.worker.server import main

sys.exit(main())
