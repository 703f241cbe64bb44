"""Build the DDF-HO Blender extension: ``dist/ddfho-<version>.zip`` (``make extension``).

Blender's builder (``blender_ext.py``, shipped inside the ``bpy`` package) only builds
a folder holding both ``__init__.py`` and ``blender_manifest.toml``.  The manifest lives
at the repository's top level and the add-on in ``ddfho_addon/``, so this script
*stages* the extension in a temporary folder:

1. checks that the manifest's ``version`` equals ``ddfho.__version__``
   (``core/ddfho/__init__.py``) and pyproject's ``version``;
2. builds the ``ddfho`` wheel (``pip wheel --no-deps`` from a clean copy of the
   library's sources, so stale ``build/`` and ``*.egg-info`` folders never leak in)
   into ``wheels/``;
3. downloads the wheels of ddfho's pure-Python runtime dependencies the add-on side
   can use (:data:`PURE_DEPENDENCIES`), at exactly the versions installed in the
   running environment (``pip download --no-deps --only-binary=:all:``; pip's cache
   makes reruns work offline).  Every bundled wheel must be ``py3-none-any``; numpy
   comes with Blender and torch is deliberately not bundled (the reconstruction runs
   in a separate worker interpreter);
4. copies ``ddfho_addon/*`` (without caches) and the manifest beside ``wheels/``;
   the top-level manifest is the source and lists no wheels: the ``wheels = [...]``
   list is written into the *staged* copy only;
5. runs ``blender_ext.py build``, then ``blender_ext.py validate`` on the zip, and
   prints the zip's path and size.

Run it with the project's virtual environment (it has bpy)::

    .venv/bin/python .ci/build_extension.py [--out DIR]
"""

from __future__ import annotations

import argparse
import ast
import importlib.metadata
import importlib.util
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MANIFEST = REPO / "blender_manifest.toml"
ADDON_DIR = REPO / "ddfho_addon"
PYPROJECT = REPO / "pyproject.toml"
LIBRARY_INIT = REPO / "core" / "ddfho" / "__init__.py"
# Files the ddfho wheel is built from (a clean copy, see build_ddfho_wheel).
LIBRARY_SOURCES = ("pyproject.toml", "README.md", "core")
# Runtime dependencies of ddfho that are pure Python and usable inside Blender.
PURE_DEPENDENCIES = ("trimesh", "tqdm")
# Never staged: caches, dot-files, build leftovers.
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", ".*", "*.egg-info", "build", "tests")
# Left out of the wheel inside the extension: only the worker (in its own environment,
# with its own ddfho) loads the default model and the examples; Blender never does.
WORKER_ONLY = ("core/ddfho/models", "core/ddfho/examples")


class BuildError(Exception):
    """A build step failed; the message says which and why, in one line."""


def run(cmd: list[str], what: str) -> str:
    """Run ``cmd``; return its output, or raise :class:`BuildError` naming ``what``."""
    proc = subprocess.run(cmd, capture_output=True, text=True)
    output = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0:
        lines = [line for line in output.splitlines() if line.strip()]
        detail = lines[-1].strip() if lines else "no output"
        sys.stderr.write(output + "\n")
        raise BuildError(f"{what} failed (exit {proc.returncode}): {detail}")
    return output


def read_toml(path: Path) -> dict:
    """Parse a TOML file."""
    with path.open("rb") as fh:
        return tomllib.load(fh)


def library_version() -> str:
    """``__version__`` as written in ``core/ddfho/__init__.py`` (read, not imported)."""
    for node in ast.parse(LIBRARY_INIT.read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__version__" for t in node.targets):
            return ast.literal_eval(node.value)
    raise BuildError(f"no __version__ in {LIBRARY_INIT.relative_to(REPO)}")


def check_versions(manifest: dict) -> str:
    """Return the version after checking manifest, pyproject and ddfho.__version__ agree."""
    versions = {
        "blender_manifest.toml": manifest["version"],
        "pyproject.toml": read_toml(PYPROJECT)["project"]["version"],
        "core/ddfho/__init__.py": library_version(),
    }
    if len(set(versions.values())) != 1:
        found = ", ".join(f"{where} has {v}" for where, v in versions.items())
        raise BuildError(f"version mismatch ({found}); make them equal")
    return manifest["version"]


def blender_ext() -> list[str]:
    """Command prefix running Blender's extension tool from the installed bpy package."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError(f"bpy is not installed in {sys.executable}; run 'make setup'")
    found = sorted(Path(spec.submodule_search_locations[0]).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError("blender_ext.py not found inside the bpy package")
    return [sys.executable, str(found[-1])]


def valid_tags_arg(tool: list[str]) -> str:
    """``--valid-tags`` pointing at Blender's tag list, so tags are checked too."""
    tags = Path(tool[1]).parents[3] / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    return f"--valid-tags={tags}" if tags.is_file() else "--valid-tags="


def check_pure(wheel: Path) -> None:
    """Raise unless ``wheel`` is a pure-Python wheel (``*-none-any.whl``, Python 3)."""
    python_tag, abi_tag, platform_tag = wheel.stem.split("-")[-3:]
    if abi_tag != "none" or platform_tag != "any" or "py3" not in python_tag.split("."):
        raise BuildError(f"{wheel.name} is not a pure-Python (py3-none-any) wheel")


def build_ddfho_wheel(wheels_dir: Path, scratch: Path) -> Path:
    """Build the ddfho wheel from a clean copy of the library's sources."""
    src = scratch / "ddfho-src"
    src.mkdir()
    for name in LIBRARY_SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=IGNORE)
        else:
            shutil.copy2(path, src / name)
    for rel in WORKER_ONLY:
        data = src / rel
        if data.is_dir():  # keep the Python modules, drop the data files
            for f in data.rglob("*"):
                if f.is_file() and f.suffix != ".py":
                    f.unlink()
    # Build isolation: pyproject's build requirements, not whatever setuptools this venv has.
    pip_wheel = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps"]
    what = "building the ddfho wheel (needs the package index or pip's cache)"
    run([*pip_wheel, "-w", str(wheels_dir), str(src)], what)
    (wheel,) = wheels_dir.glob("ddfho-*.whl")
    return wheel


def download_wheel(name: str, wheels_dir: Path) -> Path:
    """Download ``name``'s wheel at the version installed here; return its path."""
    try:
        version = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        raise BuildError(f"{name} is not installed in {sys.executable}; run 'make setup'") from None
    dest = wheels_dir / name
    pip_download = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:"]
    run(
        [*pip_download, "-d", str(dest), f"{name}=={version}"],
        f"downloading the {name}=={version} wheel (needs the package index or pip's cache)",
    )
    (wheel,) = dest.glob("*.whl")
    return wheel.rename(wheels_dir / wheel.name)


def collect_wheels(wheels_dir: Path, scratch: Path) -> list[Path]:
    """The ddfho wheel and its pure dependencies' wheels, all checked pure."""
    wheels = [build_ddfho_wheel(wheels_dir, scratch)]
    wheels += [download_wheel(name, wheels_dir) for name in PURE_DEPENDENCIES]
    for wheel in wheels:
        check_pure(wheel)
    return sorted(wheels)


def manifest_with_wheels(text: str, wheel_names: list[str]) -> str:
    """The manifest's text with a top-level ``wheels = [...]`` inserted before its first table."""
    lines = text.splitlines(keepends=True)
    if any(line.startswith("wheels") for line in lines):
        raise BuildError("blender_manifest.toml must not list wheels; the build writes them")
    entries = "".join(f'  "./wheels/{name}",\n' for name in wheel_names)
    block = f"wheels = [\n{entries}]\n\n"
    first_table = next((i for i, line in enumerate(lines) if line.startswith("[")), len(lines))
    return "".join(lines[:first_table]) + block + "".join(lines[first_table:])


def stage(stage_dir: Path, scratch: Path) -> None:
    """Fill ``stage_dir`` with the add-on, its wheels and the manifest listing them."""
    shutil.copytree(ADDON_DIR, stage_dir, ignore=IGNORE)
    wheels = collect_wheels(stage_dir / "wheels", scratch)
    text = manifest_with_wheels(MANIFEST.read_text(), [w.name for w in wheels])
    (stage_dir / MANIFEST.name).write_text(text)


def build(out_dir: Path) -> Path:
    """Build and validate the extension zip in ``out_dir``; return its path."""
    version = check_versions(read_toml(MANIFEST))
    tool = blender_ext()
    tags = valid_tags_arg(tool)
    out_dir.mkdir(parents=True, exist_ok=True)
    zip_path = out_dir / f"ddfho-{version}.zip"
    zip_path.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="ddfho-extension-") as tmp:
        stage_dir = Path(tmp) / "ddfho"
        stage(stage_dir, Path(tmp))
        run([*tool, "build", "--source-dir", str(stage_dir), "--output-filepath", str(zip_path), tags],
            "blender_ext.py build")
    run([*tool, "validate", str(zip_path), tags], "blender_ext.py validate")
    return zip_path


def main(argv: list[str] | None = None) -> int:
    """Command line: build into ``--out`` (default ``dist/``), print the zip and its size."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "dist", help="output folder (default: dist/)")
    args = parser.parse_args(argv)
    try:
        zip_path = build(args.out.resolve())
    except BuildError as exc:
        print(f"build_extension: error: {exc}", file=sys.stderr)
        return 1
    print(f"{zip_path} ({zip_path.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
