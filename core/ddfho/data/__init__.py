"""On-disk datasets: ddfho's synthetic sample format (reader and atomic writer).
Format: ``docs/dataset-format.md``."""
