"""The extension package: the per-platform zips that ``tools/build-extension`` makes, installed
into a fresh Blender user profile (bpy 5.3 from .venv, and bpy 4.2 LTS from .venv-4.2) and baked
through the installed copy; and the error panel that stands in when a bundled wheel fails to
import.

A fresh bpy process is needed wherever the profile matters (``BLENDER_USER_RESOURCES`` is read
when bpy starts), so those parts run this file as a script in a subprocess (``python
tests/test_extension.py install ZIP RESULT.json``) and assert on the JSON it writes.
"""
import importlib
import importlib.abc
import importlib.machinery
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import build_extension  # noqa: E402  (tools/ is not a package)

MODULE = "bl_ext.user_default.radiosity_baker"
#: A coarse Cornell box (4 × 4 quads a wall, no subdivision): under a second to bake.
CORNELL_RESOLUTION = 4
BAKE = {"element_size": 0.25, "max_depth": 0}
VENV_42 = os.path.join(ROOT, ".venv-4.2", "bin", "python")


# --- the child process (runs without pytest's conftest; no asserts: the parent checks) -------

class _WheelsFromProfileOnly(importlib.abc.MetaPathFinder):
    """Finds embreex and xatlas only where the installed extension put them (inside the user
    profile), hiding the development venv's copies, as on a Blender that has only its own
    Python."""

    def __init__(self, profile):
        self.profile = profile

    def find_spec(self, name, path=None, target=None):
        if name not in build_extension.WHEELS:
            return None
        where = [p for p in sys.path if os.path.abspath(p).startswith(self.profile)]
        spec = importlib.machinery.PathFinder.find_spec(name, where)
        if spec is None:
            raise ModuleNotFoundError(f"No module named {name!r} in the user profile", name=name)
        return spec


def _state(bpy):
    """What of the add-on Blender has registered now."""
    return {"enabled": MODULE in bpy.context.preferences.addons,
            "bake_operator": "bake" in dir(bpy.ops.radiosity),
            "scene_settings": hasattr(bpy.types.Scene, "radiosity"),
            "classes": sorted(c for c in dir(bpy.types) if c.startswith("RADIOSITY_"))}


def _mean_colours(bpy, name="Radiosity"):
    import numpy as np
    means, finite = {}, True
    for blender_object in bpy.context.scene.objects:
        if blender_object.type != "MESH" or name not in blender_object.data.color_attributes:
            continue
        attr = blender_object.data.color_attributes[name]
        rgba = np.zeros(len(attr.data) * 4, np.float32)
        attr.data.foreach_get("color", rgba)
        rgb = rgba.reshape(-1, 4)[:, :3]
        finite = finite and bool(np.isfinite(rgb).all())
        means[blender_object.name] = rgb.mean(0).tolist()
    return means, finite


def child_install(zip_path, result_path):
    """Install ``zip_path`` into the profile in ``BLENDER_USER_RESOURCES``, enable it, bake the
    Cornell box with the installed copy, uninstall; write what was seen to ``result_path``."""
    profile = os.path.realpath(os.environ["BLENDER_USER_RESOURCES"])
    sys.meta_path.insert(0, _WheelsFromProfileOnly(profile))
    import bpy

    r = {"python": list(sys.version_info[:2]), "bpy": list(bpy.app.version)}
    r["install"] = sorted(bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True))
    r["after_install"] = _state(bpy)
    r["module_file"] = os.path.realpath(sys.modules[MODULE].__file__)
    r["wheel_files"] = {n: os.path.realpath(importlib.import_module(n).__file__)
                        for n in build_extension.WHEELS}
    repos = {repo.module: repo.directory for repo in bpy.context.preferences.extensions.repos}
    package_dir = os.path.join(repos["user_default"], "radiosity_baker")
    site_packages = [p for p in sys.path if os.path.realpath(p).startswith(profile)]
    r["package_dir"], r["site_packages"] = package_dir, site_packages

    demo = importlib.import_module(MODULE + ".operators.demo")
    r["demo_file"] = os.path.realpath(demo.__file__)
    demo.cornell_scene(resolution=CORNELL_RESOLUTION)   # factory settings: disables add-ons
    r["after_factory_settings"] = _state(bpy)
    bpy.ops.preferences.addon_enable(module=MODULE)     # as a new process would
    r["after_enable"] = _state(bpy)
    r["bake"] = sorted(bpy.ops.radiosity.bake(**BAKE))
    r["means"], r["finite"] = _mean_colours(bpy)

    repo_index = [repo.module for repo in bpy.context.preferences.extensions.repos].index(
        "user_default")
    r["uninstall"] = sorted(bpy.ops.extensions.package_uninstall(
        repo_index=repo_index, pkg_id="radiosity_baker"))
    r["after_uninstall"] = _state(bpy)
    r["left_in_profile"] = sorted(
        os.path.relpath(os.path.join(folder, f), profile)
        for folder, _, files in os.walk(package_dir) for f in files) + sorted(
        os.path.relpath(os.path.join(sp, n), profile) for sp in site_packages if os.path.isdir(sp)
        for n in os.listdir(sp))
    with open(result_path, "w") as fh:
        json.dump(r, fh, indent=1)


def child_error_panel(fake_dir, result_path):
    """Register the source add-on with ``fake_dir`` (a broken wheel) first on sys.path."""
    sys.path.insert(0, fake_dir)
    import bpy
    import radiosity_baker

    r = {"error": radiosity_baker.dependency_error()}
    radiosity_baker.register()
    r["after_register"] = _state(bpy)
    panels = {}
    for name in r["after_register"]["classes"]:
        cls = getattr(bpy.types, name)
        panels[name] = {k: getattr(cls, k, None) for k in
                        ("bl_space_type", "bl_region_type", "bl_context", "bl_category")}
    r["panels"] = panels
    r["lines"] = radiosity_baker.error_lines(*r["error"])
    radiosity_baker.unregister()
    r["after_unregister"] = _state(bpy)
    with open(result_path, "w") as fh:
        json.dump(r, fh, indent=1)


# --- the tests ------------------------------------------------------------------------------

def _run_child(python, args, env=None, timeout=120):
    run = subprocess.run([python, os.path.abspath(__file__), *args], capture_output=True,
                         text=True, timeout=timeout, env={**os.environ, **(env or {})})
    assert run.returncode == 0, f"child failed:\n{run.stdout[-3000:]}\n{run.stderr[-6000:]}"
    with open(args[-1]) as fh:
        return json.load(fh)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The zips, built into a temporary folder from the working tree (wheels cached in wheels/)."""
    return build_extension.build(out=str(tmp_path_factory.mktemp("extension")), log=lambda m: None)


@pytest.fixture(scope="module")
def in_tree_means():
    """The same bake done by the source tree in this process: mean colour per object."""
    import bpy
    import radiosity_baker
    from radiosity_baker.operators import demo
    demo.cornell_scene(resolution=CORNELL_RESOLUTION)
    radiosity_baker.register()
    try:
        assert bpy.ops.radiosity.bake(**BAKE) == {"FINISHED"}
        means, finite = _mean_colours(bpy)
    finally:
        radiosity_baker.unregister()
    assert finite and len(means) >= 7
    return means


def test_repository_manifest_validates():
    build_extension.validate(ROOT)
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as fh:
        manifest = tomllib.load(fh)
    assert (manifest["schema_version"], manifest["id"], manifest["type"]) == (
        "1.0.0", "radiosity_baker", "add-on")
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert manifest["permissions"]["files"] and not manifest["permissions"]["files"].endswith(".")
    assert set(manifest["platforms"]) == set(build_extension.PLATFORM_TAGS)


def test_validator_rejects_a_bad_manifest(tmp_path):
    # The validator is real: a tagline ending in a full stop is refused.
    with open(os.path.join(ROOT, "blender_manifest.toml")) as fh:
        text = re.sub(r'(?m)^tagline = ".*"$', 'tagline = "Ends with a full stop."', fh.read())
    (tmp_path / "blender_manifest.toml").write_text(text)
    with pytest.raises(build_extension.BuildError, match="tagline"):
        build_extension.validate(str(tmp_path))


def test_every_platform_has_every_wheel(built):
    # blender-notes.md: embreex and xatlas publish cp311 and cp313 wheels for all four platforms.
    assert built.excluded == {}
    assert sorted(built.zips) == sorted(build_extension.PLATFORM_TAGS)
    for platform in build_extension.PLATFORM_TAGS:
        for python in build_extension.PYTHONS:
            wheels = built.wheels[platform, python]
            names = sorted(os.path.basename(w).split("-")[0] for w in wheels)
            assert names == sorted(build_extension.WHEELS), (platform, python)


def test_staged_manifest_validates_and_lists_the_wheels(built):
    build_extension.validate(built.stage)
    with open(os.path.join(built.stage, "blender_manifest.toml"), "rb") as fh:
        manifest = tomllib.load(fh)
    assert len(manifest["wheels"]) == 16
    for wheel in manifest["wheels"]:
        assert os.path.isfile(os.path.join(built.stage, wheel)), wheel
        name, version = os.path.basename(wheel).split("-")[:2]
        assert build_extension.WHEELS[name] == version


FORBIDDEN = ("tests/", "docs/", "bench/", "tools/", ".ci/", "out/", "__pycache__/", ".venv")
FORBIDDEN_SUFFIXES = (".pyc", ".blend1", ".egg-info", "/cli.py", "/pyproject.toml")


@pytest.mark.parametrize("platform", sorted(build_extension.PLATFORM_TAGS))
def test_zip_holds_the_add_on_and_its_platforms_wheels(built, platform):
    path = built.zips[platform]
    build_extension.validate(path)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
    for name in names:
        slashed = "/" + name
        assert not any(f"/{f}" in slashed for f in FORBIDDEN), name
        assert not any(slashed.endswith(s) or f"{s}/" in slashed for s in FORBIDDEN_SUFFIXES), name
    for needed in ("__init__.py", "blender_manifest.toml", "core/raycast.py", "core/solver.py",
                   "operators/bake.py", "operators/demo.py", "addon/panels.py"):
        assert needed in names, needed
    wheels = sorted(n for n in names if n.startswith("wheels/"))
    expected = sorted("wheels/" + os.path.basename(w) for py in build_extension.PYTHONS
                      for w in built.wheels[platform, py])
    assert wheels == expected and len(wheels) == 4
    assert manifest["build"]["generated"]["platforms"] == [platform]
    assert sorted(manifest["build"]["generated"]["wheels"]) == ["./" + w for w in expected]


def test_staged_modules_import_the_add_on_relatively(built, tmp_path):
    assert build_extension.absolute_import_problems(built.stage) == []
    # …and the check does find an absolute import of the add-on's own modules.
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "bad.py").write_text("import os\nfrom radiosity_baker.core import x\n"
                                              "import core.solver\nimport requests\n")
    problems = build_extension.absolute_import_problems(str(tmp_path))
    assert [p.split(": ")[0] for p in problems] == ["core/bad.py:2", "core/bad.py:3",
                                                    "core/bad.py:4"]


def _check_install(result, profile, in_tree_means, python):
    assert result["python"] == list(python)
    assert result["install"] == ["FINISHED"]
    # Installed, enabled, registered, and it is the installed copy that runs.
    assert result["after_install"]["enabled"] and result["after_install"]["bake_operator"]
    assert result["module_file"].startswith(profile) and result["demo_file"].startswith(profile)
    for name, path in result["wheel_files"].items():   # the zip's wheels, for this Python
        assert path.startswith(profile), (name, path)
        assert f"python{python[0]}.{python[1]}" in path, path
    assert "RADIOSITY_PT_dependency_error_render" not in result["after_install"]["classes"]
    assert not result["after_factory_settings"]["bake_operator"]
    assert result["after_enable"]["enabled"] and result["after_enable"]["scene_settings"]
    # The bake: finite, non-zero, the red and green walls coloured, equal to the in-tree bake.
    assert result["bake"] == ["FINISHED"] and result["finite"]
    means = result["means"]
    assert sorted(means) == sorted(in_tree_means)
    assert all(min(rgb) >= 0 and max(rgb) > 1e-3 for rgb in means.values()), means
    assert means["LeftWall"][0] > 3 * means["LeftWall"][1]       # red
    assert means["RightWall"][1] > 1.5 * means["RightWall"][0]   # green
    for name, rgb in means.items():
        for ours, ref in zip(rgb, in_tree_means[name]):
            assert abs(ours - ref) <= 0.01 * abs(ref) + 1e-6, (name, rgb, in_tree_means[name])
    # Uninstalled cleanly: nothing registered, no files left (add-on nor wheels).
    assert result["uninstall"] == ["FINISHED"]
    after = result["after_uninstall"]
    assert not after["enabled"] and not after["bake_operator"] and not after["scene_settings"]
    assert after["classes"] == []
    assert not os.path.exists(result["package_dir"])
    assert result["left_in_profile"] == []


def test_install_bake_uninstall_in_blender_5(built, in_tree_means, tmp_path):
    profile = os.path.realpath(tmp_path / "profile")
    result = _run_child(sys.executable, ["install", built.zips["linux-x64"],
                                         str(tmp_path / "result.json")],
                        env={"BLENDER_USER_RESOURCES": profile})
    assert result["bpy"][:2] >= [5, 1]
    _check_install(result, profile, in_tree_means, (3, 13))


def _python_311():
    if shutil.which("python3.11"):
        return shutil.which("python3.11")
    try:
        versions = subprocess.run(["pyenv", "versions", "--bare"], capture_output=True,
                                  text=True).stdout.split()
    except OSError:
        return None
    return next((v for v in versions if v.startswith("3.11.")), None)


def test_install_bake_uninstall_in_blender_4_2_lts(built, in_tree_means, tmp_path):
    if not os.path.exists(VENV_42):
        if _python_311() is None:
            pytest.skip("no Python 3.11 (python3.11 or a pyenv 3.11.x), so no bpy 4.2 to test "
                        "the Blender 4.2 LTS line with")
        pytest.fail(f"{VENV_42} is missing although a Python 3.11 exists: run tools/setup-venv")
    profile = os.path.realpath(tmp_path / "profile")
    result = _run_child(VENV_42, ["install", built.zips["linux-x64"],
                                  str(tmp_path / "result.json")],
                        env={"BLENDER_USER_RESOURCES": profile})
    assert result["bpy"][:2] == [4, 2]
    _check_install(result, profile, in_tree_means, (3, 11))


@pytest.mark.parametrize("module", sorted(build_extension.WHEELS))
def test_error_panel_when_a_wheel_fails_to_import(module, tmp_path):
    fake = tmp_path / "fake" / module
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(
        f"raise ImportError('{module}: cannot open shared object file (test)')\n")
    result = _run_child(sys.executable, ["error-panel", str(tmp_path / "fake"),
                                         str(tmp_path / "result.json")])
    assert result["error"] == [module, f"ImportError: {module}: cannot open shared object file "
                                       "(test)"]
    after = result["after_register"]
    assert after["classes"] == ["RADIOSITY_PT_dependency_error_render",
                                "RADIOSITY_PT_dependency_error_sidebar"]
    assert not after["bake_operator"] and not after["scene_settings"]
    assert result["panels"]["RADIOSITY_PT_dependency_error_render"]["bl_context"] == "render"
    assert result["panels"]["RADIOSITY_PT_dependency_error_sidebar"]["bl_category"] == "Radiosity"
    text = "\n".join(result["lines"])
    assert f"could not load {module}" in text and "cannot open shared object file" in text
    assert "radiosity_baker-0.1.0-linux_x64.zip" in text and "docs/install.md" in text
    assert result["after_unregister"]["classes"] == []


def _main(argv):
    commands = {"install": child_install, "error-panel": child_error_panel}
    commands[argv[0]](*argv[1:])


if __name__ == "__main__":
    _main(sys.argv[1:])
