"""The Blender extension zip (``make extension``): built, validated, installed, enabled.

The zip is built once per module by ``.ci/build_extension.py --out TMP`` (downloading
the pure-Python dependency wheels needs the package index or pip's cache; when that
fails the tests fail with the build's message).  Installing runs in a subprocess with
a fresh ``BLENDER_USER_RESOURCES``, exactly as a user installs a zip, with torch made
unimportable first.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

import ddfho

pytestmark = pytest.mark.bpy

REPO = Path(__file__).resolve().parents[2]
BUILD_SCRIPT = REPO / ".ci" / "build_extension.py"
ADDON_MODULE = "bl_ext.user_default.ddfho"
BUNDLED = ("ddfho", "trimesh", "tqdm")

# Runs inside a fresh interpreter with BLENDER_USER_RESOURCES set; argv = phase, zip.
# Phase "install" installs the zip as a user does (enable_on_install); phase "restart"
# is a later Blender session that enables the installed add-on.  Each phase then
# disables, enables again (unregister must leave nothing that breaks a second
# register) and disables, recording the state after every step.
SESSION_SCRIPT = textwrap.dedent(
    """
    import json, sys
    sys.modules["torch"] = None  # `import torch` now fails: the add-on must not need it
    import bpy, addon_utils

    MODULE = {module!r}
    phase, zip_path = sys.argv[1:3]
    errors = []
    report = {{}}
    types_before = set(dir(bpy.types))

    def state():
        return {{
            "in_preferences": MODULE in bpy.context.preferences.addons,
            "check": list(addon_utils.check(MODULE)),
            "types": sorted(set(dir(bpy.types)) - types_before),
        }}

    def toggle(enable):
        action = addon_utils.enable if enable else addon_utils.disable
        action(MODULE, default_set=True, handle_error=lambda ex: errors.append(repr(ex)))

    if phase == "install":
        report["install"] = sorted(bpy.ops.extensions.package_install_files(
            filepath=zip_path, repo="user_default", enable_on_install=True))
    else:
        toggle(True)
    report["enabled"] = state()
    report["modules"] = {{name: __import__(name).__file__ for name in {bundled!r}}}
    for step, enable in (("disabled", False), ("reenabled", True), ("redisabled", False)):
        toggle(enable)
        report[step] = state()
    report["errors"] = errors
    print("REPORT " + json.dumps(report))
    """
).format(module=ADDON_MODULE, bundled=BUNDLED)


def load_build_script():
    """The build script as a module (it lives in .ci/, not a package)."""
    spec = importlib.util.spec_from_file_location("build_extension", BUILD_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_python(args: list[str], *, env: dict | None = None, cwd: Path | None = None, timeout: float = 180):
    """Run this interpreter with ``args``; return the completed process (output captured)."""
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout
    )


@pytest.fixture(scope="module")
def build():
    """The build script's module (its helpers locate Blender's tool)."""
    return load_build_script()


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory) -> Path:
    """Build the extension zip once into a temporary folder."""
    out = tmp_path_factory.mktemp("extension")
    proc = run_python([str(BUILD_SCRIPT), "--out", str(out)])
    if proc.returncode != 0:
        pytest.fail(f"build_extension.py failed:\n{proc.stdout}{proc.stderr}", pytrace=False)
    (zip_path,) = out.glob("*.zip")
    return zip_path


@pytest.fixture(scope="module")
def zip_names(extension_zip) -> list[str]:
    """The paths inside the extension zip."""
    with zipfile.ZipFile(extension_zip) as zf:
        return zf.namelist()


@pytest.fixture(scope="module")
def zip_manifest(extension_zip) -> dict:
    """The manifest inside the zip (the staged copy, with its wheels list)."""
    with zipfile.ZipFile(extension_zip) as zf:
        return tomllib.loads(zf.read("blender_manifest.toml").decode())


def junk(names: list[str]) -> list[str]:
    """Paths that must never ship: caches, compiled files, tests."""
    return [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".pyo")) or n.startswith("tests/")]


def test_zip_named_after_version(extension_zip):
    assert extension_zip.name == f"ddfho-{ddfho.__version__}.zip"


def test_blender_validator_accepts_zip(build, extension_zip):
    tool = build.blender_ext()
    proc = run_python([*tool[1:], "validate", str(extension_zip), build.valid_tags_arg(tool)])
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_zip_contents(extension_zip, zip_names, zip_manifest):
    assert {"__init__.py", "blender_manifest.toml"} <= set(zip_names)
    wheels = sorted(name for name in zip_names if name.endswith(".whl"))
    # Blender's validator does not check that listed wheels exist: check it here.
    assert sorted(w.removeprefix("./") for w in zip_manifest["wheels"]) == wheels
    assert {Path(w).name.split("-")[0] for w in wheels} == set(BUNDLED)
    assert all(w.startswith("wheels/") and w.endswith("-none-any.whl") for w in wheels)
    assert junk(zip_names) == []
    (library_wheel,) = [w for w in wheels if Path(w).name.startswith("ddfho-")]
    with zipfile.ZipFile(extension_zip) as zf, zipfile.ZipFile(zf.open(library_wheel)) as whl:
        assert junk(whl.namelist()) == []
        # the default model and the examples are the worker's, not Blender's
        assert not [n for n in whl.namelist() if n.startswith(("ddfho/models/", "ddfho/examples/"))
                    and not n.endswith(".py")]
        assert "ddfho/hand/data/open_hand_rig.npz" in whl.namelist()  # the rig Add Hand builds


def test_manifest_version_is_library_version(zip_manifest):
    top_level = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert zip_manifest["version"] == top_level["version"] == ddfho.__version__
    assert zip_manifest["id"] == "ddfho"
    assert "wheels" not in top_level  # the build writes the list into the staged copy


def test_version_mismatch_is_a_clear_error(build):
    with pytest.raises(build.BuildError, match=r"version mismatch .*blender_manifest.toml has 9\.9\.9"):
        build.check_versions({"version": "9.9.9"})


def run_session(phase: str, zip_path: Path, user: Path, tmp_path: Path) -> dict:
    """Run one Blender session (:data:`SESSION_SCRIPT`); check its steps; return its report."""
    script = tmp_path / "session.py"
    script.write_text(SESSION_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["BLENDER_USER_RESOURCES"] = str(user)
    proc = run_python([str(script), phase, str(zip_path)], env=env, cwd=tmp_path)
    output = proc.stdout + proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("REPORT ")]
    assert proc.returncode == 0 and lines, output
    report = json.loads(lines[-1].removeprefix("REPORT "))
    assert report["errors"] == [], output
    for step in ("enabled", "reenabled"):
        assert report[step]["in_preferences"] and report[step]["check"] == [True, True], (phase, step, output)
    for step in ("disabled", "redisabled"):
        assert report[step] == {"in_preferences": False, "check": [False, False], "types": []}, (phase, step, output)
    assert report["enabled"]["types"] == report["reenabled"]["types"]
    assert "Traceback" not in proc.stderr, output
    return report


def test_installs_and_enables_without_torch(extension_zip, tmp_path):
    user = tmp_path / "blender-user"
    (user / "extensions" / "user_default").mkdir(parents=True)
    installed = run_session("install", extension_zip, user, tmp_path)
    assert installed["install"] == ["FINISHED"]
    # A wheel installed in a running session is *appended* to sys.path (addon_utils),
    # so the environment's own ddfho/trimesh may win until Blender restarts; at startup
    # Blender puts the extensions' site-packages first.  Check the bundled wheels there.
    restarted = run_session("restart", extension_zip, user, tmp_path)
    site_packages = user / "extensions" / ".local" / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    for name, path in restarted["modules"].items():
        assert Path(path).is_relative_to(site_packages), (name, path)


# A later session of an installed extension: reconstruct with the add-on from the zip
# (its bundled ddfho; torch unimportable in Blender) and a worker in this venv.
RECONSTRUCT_SCRIPT = textwrap.dedent(
    """
    import json, sys
    sys.modules["torch"] = None
    import bpy, addon_utils

    MODULE = {module!r}
    photo, checkpoint, worker = sys.argv[1:4]
    addon_utils.enable(MODULE, default_set=True)
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.worker_python, prefs.checkpoint = worker, checkpoint
    steps = [sorted(bpy.ops.ddfho.set_reference(filepath=photo, focal_px=200.0)),
             sorted(bpy.ops.ddfho.add_hand(preset="wrap")),]
    bpy.context.scene.ddfho.quality = "draft"
    steps.append(sorted(bpy.ops.ddfho.reconstruct()))
    obj = bpy.data.objects.get("photo")
    import ddfho
    print("REPORT " + json.dumps({{"steps": steps, "vertices": len(obj.data.vertices) if obj else 0,
                                  "collection": [c.name for c in obj.users_collection] if obj else [],
                                  "ddfho": ddfho.__file__}}))
    """
).format(module=ADDON_MODULE)


def test_installed_extension_reconstructs_through_the_worker(extension_zip, tmp_path):
    from tests.addon.addon_helpers import fixed_shape_checkpoint, write_photo

    user = tmp_path / "blender-user"
    (user / "extensions" / "user_default").mkdir(parents=True)
    run_session("install", extension_zip, user, tmp_path)
    photo = write_photo(tmp_path / "photo.png")
    checkpoint = fixed_shape_checkpoint(tmp_path / "fixed.pt")
    script = tmp_path / "reconstruct.py"
    script.write_text(RECONSTRUCT_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["BLENDER_USER_RESOURCES"] = str(user)
    proc = run_python([str(script), str(photo), str(checkpoint), sys.executable], env=env, cwd=tmp_path, timeout=300)
    output = proc.stdout + proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("REPORT ")]
    assert proc.returncode == 0 and lines, output
    report = json.loads(lines[-1].removeprefix("REPORT "))
    assert report["steps"] == [["FINISHED"]] * 3, output
    assert report["vertices"] > 100 and report["collection"] == ["DDF-HO"], output
    assert Path(report["ddfho"]).is_relative_to(user / "extensions" / ".local"), report["ddfho"]
    # The installed copy of the batch script runs headless too (`blender -b -P <extension>/batch.py`);
    # its folder is named "ddfho" like the library, which must not shadow it.
    installed_batch = user / "extensions" / "user_default" / "ddfho" / "batch.py"
    item = {"image": str(photo), "hand": {"pose": [0.0] * 45, "transl": [0.0, 0.0, 0.5]},
            "camera": {"K": [[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]]}}
    (tmp_path / "one.jsonl").write_text(json.dumps(item) + "\n")
    proc = run_python([str(installed_batch), "--", "--manifest", str(tmp_path / "one.jsonl"), "--out",
                       str(tmp_path / "out"), "--python", sys.executable, "--checkpoint", str(checkpoint),
                       "--quality", "draft"], env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "out" / "photo.ply").is_file() and (tmp_path / "out" / "results.blend").is_file()
