"""Build the Blender extension zips: one per platform, each bundling the embreex and xatlas wheels
for Python 3.11 (Blender 4.2–5.0) and 3.13 (Blender 5.1+).

Steps: download the pinned wheels into ``wheels/`` (a cache, re-used when present) → copy the
extension source into ``build/radiosity_baker`` (no tests, docs, benchmarks, tools, caches, CLI)
→ check that every staged module imports the add-on's own modules relatively → write the staged
``blender_manifest.toml`` with ``wheels = [...]`` and the platforms that have every wheel →
validate and build with Blender's own ``blender_ext.py`` (``--split-platforms``) into ``dist/``.

numpy is not bundled: Blender ships it. Run ``tools/build-extension`` (this module with the
project's ``.venv``, which has the bpy module that carries ``blender_ext.py``).
"""
import argparse
import ast
import concurrent.futures
import dataclasses
import glob
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXTENSION_ID = "radiosity_baker"

#: The wheels bundled in every zip, pinned (the add-on is tested against exactly these).
WHEELS = {"embreex": "4.4.0.post1", "xatlas": "0.0.11"}

#: Blender 4.2–5.0 run Python 3.11, Blender 5.1+ Python 3.13.
PYTHONS = ("3.11", "3.13")

#: Blender platform → pip ``--platform`` tags accepted for it. Blender 4.2 needs glibc 2.28 on
#: Linux and macOS 11.2 on a Mac, but wheels built for a newer macOS are taken too (embreex 4.4's
#: need macOS 13): :func:`macos_minimum` reports what a zip needs, and the docs say it.
PLATFORM_TAGS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64",
                  "manylinux2014_x86_64", "manylinux2010_x86_64", "manylinux1_x86_64"),
    "macos-arm64": ("macosx_14_0_arm64", "macosx_13_0_arm64", "macosx_12_0_arm64",
                    "macosx_11_0_arm64", "macosx_11_0_universal2", "macosx_10_9_universal2"),
    "macos-x64": ("macosx_14_0_x86_64", "macosx_13_0_x86_64", "macosx_12_0_x86_64",
                  "macosx_11_0_x86_64", "macosx_10_15_x86_64", "macosx_10_14_x86_64",
                  "macosx_10_13_x86_64", "macosx_10_12_x86_64", "macosx_10_9_x86_64",
                  "macosx_10_9_universal2"),
    "windows-x64": ("win_amd64",),
}

#: Never staged: development material, caches, build outputs, and the pip-only CLI (``cli.py``
#: imports ``radiosity_baker`` absolutely, which an extension, installed as
#: ``bl_ext.<repo>.radiosity_baker``, cannot). Names match any path component; ``/x`` only at
#: the top level.
EXCLUDE_ANYWHERE = ("__pycache__", ".pytest_cache", ".mypy_cache", ".ruff_cache", ".git",
                    ".DS_Store")
EXCLUDE_SUFFIXES = (".pyc", ".pyo", ".blend1", ".blend2", ".egg-info", ".orig", ".rej", "~")
EXCLUDE_TOP = ("tests", "docs", "bench", "tools", ".ci", "out", "demo", "build", "dist", "wheels",
               "cli.py", "pyproject.toml", "README.md", ".gitignore", ".gitattributes",
               "setup.py", "setup.cfg")
EXCLUDE_TOP_PREFIXES = (".venv", ".")

#: Modules the extension may import absolutely: Blender's own and the bundled or shipped wheels.
ALLOWED_ABSOLUTE = {"bpy", "bpy_extras", "bpy_types", "mathutils", "bmesh", "gpu", "gpu_extras",
                    "bl_math", "bl_ui", "bl_operators", "idprop", "imbuf", "aud", "freestyle",
                    "addon_utils", "numpy", *WHEELS}


class BuildError(RuntimeError):
    """Something the person building must fix (the message says what)."""


@dataclasses.dataclass(frozen=True)
class Build:
    """What :func:`build` made.

    zips : {blender platform: zip path}; wheels : {(blender platform, python): [wheel paths]};
    excluded : {blender platform: why it is not built}; stage : the staged source folder.
    """
    zips: dict
    wheels: dict
    excluded: dict
    stage: str


def _wheel_tags(filename):
    """(name, version, python tags, abi tags, platform tags) of a wheel file name."""
    parts = filename[:-len(".whl")].split("-")
    if len(parts) == 6:         # a build tag
        del parts[2]
    name, version, py, abi, plat = parts
    return (name.lower().replace("_", "-"), version, set(py.split(".")), set(abi.split(".")),
            set(plat.split(".")))


def _wheel_matches(filename, package, version, platform, python):
    try:
        name, wheel_version, py, abi, plat = _wheel_tags(filename)
    except ValueError:
        return False
    cp = "cp" + python.replace(".", "")
    return (name == package.lower().replace("_", "-") and wheel_version == version
            and (cp in py and (cp in abi or "abi3" in abi)
                 or "abi3" in abi and any(t.startswith("cp3") and int(t[3:]) <= int(cp[3:])
                                          for t in py))
            and bool(plat & set(PLATFORM_TAGS[platform])))


def macos_minimum(wheel_paths):
    """The oldest macOS (major, minor) on which every one of these wheels loads, or None when
    none is a macOS wheel."""
    versions = []
    for path in wheel_paths:
        tags = _wheel_tags(os.path.basename(path))[4]
        found = [tuple(int(x) for x in m.groups()) for t in tags
                 if (m := re.match(r"macosx_(\d+)_(\d+)_", t))]
        if found:
            versions.append(min(found))
    return max(versions) if versions else None


def _cached(cache, package, version, platform, python):
    for f in sorted(os.listdir(cache)) if os.path.isdir(cache) else ():
        if f.endswith(".whl") and _wheel_matches(f, package, version, platform, python):
            return os.path.join(cache, f)
    return None


def _download(cache, package, version, platform, python):
    """The wheel's path in ``cache`` (downloaded when missing), or None where none exists."""
    found = _cached(cache, package, version, platform, python)
    if found:
        return found
    cp = python.replace(".", "")
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
               "--only-binary=:all:", "--no-deps", "--implementation", "cp",
               "--python-version", python, "--abi", f"cp{cp}", "--abi", "abi3", "--dest", tmp]
        for tag in PLATFORM_TAGS[platform]:
            cmd += ["--platform", tag]
        run = subprocess.run(cmd + [f"{package}=={version}"], capture_output=True, text=True)
        got = [f for f in os.listdir(tmp) if f.endswith(".whl")]
        if run.returncode != 0 or len(got) != 1:
            if "No matching distribution" in run.stderr or "Could not find a version" in run.stderr:
                return None
            raise BuildError(f"pip download {package}=={version} for {platform} / Python {python} "
                             f"failed:\n{run.stderr.strip()}")
        if not _wheel_matches(got[0], package, version, platform, python):
            raise BuildError(f"pip downloaded {got[0]}, which is not for {platform} / "
                             f"Python {python}")
        dest = os.path.join(cache, got[0])
        os.replace(os.path.join(tmp, got[0]), dest)
        return dest


def download_wheels(cache=None, log=print):
    """The pinned wheels for every (platform, Python), downloaded into ``cache`` (default
    ``wheels/``) unless there already.

    Returns
    -------
    wheels : {(platform, python): [paths]} for the pairs that have every package
    missing : {(platform, python): [package==version, …]} for those that lack one
    """
    cache = cache or os.path.join(ROOT, "wheels")
    os.makedirs(cache, exist_ok=True)
    jobs = [(p, py, pkg, v) for p in PLATFORM_TAGS for py in PYTHONS for pkg, v in WHEELS.items()]
    with concurrent.futures.ThreadPoolExecutor(4) as pool:  # pip is mostly waiting on the network
        paths = list(pool.map(lambda j: _download(cache, j[2], j[3], j[0], j[1]), jobs))
    wheels, missing = {}, {}
    for (platform, python, pkg, version), path in zip(jobs, paths):
        if path is None:
            missing.setdefault((platform, python), []).append(f"{pkg}=={version}")
        else:
            wheels.setdefault((platform, python), []).append(path)
    for key in missing:
        wheels.pop(key, None)
        log(f"build-extension: no wheel for {', '.join(missing[key])} on {key[0]} / Python "
            f"{key[1]}")
    return wheels, missing


def _excluded(rel):
    parts = rel.replace(os.sep, "/").split("/")
    top = parts[0]
    return (top in EXCLUDE_TOP or top.startswith(EXCLUDE_TOP_PREFIXES)
            or any(p in EXCLUDE_ANYWHERE for p in parts)
            or any(p.endswith(EXCLUDE_SUFFIXES) for p in parts))


def stage_source(stage, source=ROOT):
    """Copy the extension's files from ``source`` into a fresh ``stage``; returns the staged
    relative paths (sorted)."""
    if os.path.exists(stage):
        shutil.rmtree(stage)
    staged = []
    for folder, dirs, files in os.walk(source):
        rel_folder = os.path.relpath(folder, source)
        dirs[:] = sorted(d for d in dirs
                         if not _excluded(os.path.normpath(os.path.join(rel_folder, d))))
        for f in sorted(files):
            rel = os.path.normpath(os.path.join(rel_folder, f))
            if _excluded(rel):
                continue
            os.makedirs(os.path.join(stage, os.path.dirname(rel)), exist_ok=True)
            shutil.copy2(os.path.join(source, rel), os.path.join(stage, rel))
            staged.append(rel.replace(os.sep, "/"))
    return staged


def absolute_import_problems(stage):
    """Every import in the staged ``.py`` files that an extension cannot make: the add-on's own
    modules imported absolutely, or anything neither standard library, Blender's nor a bundled
    wheel. Returns ["path:line: message", …]."""
    own = {EXTENSION_ID} | {n for n in os.listdir(stage)
                            if os.path.isdir(os.path.join(stage, n)) or n.endswith(".py")}
    own = {n[:-3] if n.endswith(".py") else n for n in own} - {"__init__"}
    allowed = set(sys.stdlib_module_names) | ALLOWED_ABSOLUTE
    problems = []
    for folder, _, files in os.walk(stage):
        for f in sorted(files):
            if not f.endswith(".py"):
                continue
            path = os.path.join(folder, f)
            rel = os.path.relpath(path, stage).replace(os.sep, "/")
            with open(path, encoding="utf-8") as fh:
                tree = ast.parse(fh.read(), rel)
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names = [node.module]
                elif (isinstance(node, ast.Call) and node.args
                      and isinstance(node.args[0], ast.Constant)
                      and isinstance(node.args[0].value, str)
                      and "import_module" in (getattr(node.func, "attr", None),
                                              getattr(node.func, "id", None))
                      and not node.args[0].value.startswith(".")):
                    names = [node.args[0].value]
                for name in names:
                    top = name.split(".")[0]
                    if top in own:
                        problems.append(f"{rel}:{node.lineno}: imports its own module {name!r} "
                                        "absolutely (use a relative import)")
                    elif top not in allowed:
                        problems.append(f"{rel}:{node.lineno}: imports {name!r}, which is neither "
                                        "Blender's, the standard library's nor a bundled wheel")
    return problems


def blender_ext_script():
    """Blender's extension command line (``blender_ext.py``) from the installed bpy module."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is needed to validate and build (tools/setup-venv "
                         "installs it in .venv)")
    found = []
    for location in spec.submodule_search_locations:
        found += glob.glob(os.path.join(location, "*", "scripts", "addons_core", "bl_pkg", "cli",
                                        "blender_ext.py"))
    if len(found) != 1:   # ask bpy itself (slower: starts Blender)
        out = subprocess.run(
            [sys.executable, "-c", "import bpy; print(bpy.utils.system_resource('SCRIPTS'))"],
            capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
        found = [os.path.join(out, "addons_core", "bl_pkg", "cli", "blender_ext.py")]
    if not os.path.isfile(found[0]):
        raise BuildError(f"blender_ext.py not found in the bpy module ({found[0]})")
    return found[0]


def _valid_tags(script):
    """Blender's list of tags (extensions.blender.org's), which Blender itself validates with."""
    tags = os.path.join(os.path.dirname(script), "..", "..", "..", "modules", "_bpy_internal",
                        "extensions", "tags.py")
    return os.path.normpath(tags) if os.path.isfile(tags) else ""


def blender_ext(*args):
    """Run ``blender_ext.py`` with ``args``; returns its output, raises BuildError on failure."""
    script = blender_ext_script()
    cmd = [sys.executable, script, *args]
    if args[0] in ("validate", "build"):
        cmd.append(f"--valid-tags={_valid_tags(script)}")
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise BuildError(f"blender_ext {args[0]} failed:\n{(run.stdout + run.stderr).strip()}")
    return run.stdout


def validate(path):
    """Validate the manifest of a source folder or a zip with Blender's validator."""
    return blender_ext("validate", path)


def _toml_list(items):
    return "[\n" + "".join(f'  "{i}",\n' for i in items) + "]"


def write_manifest(stage, platforms, wheel_files):
    """The staged manifest: the repository's with ``platforms``, ``wheels`` and a ``[build]``
    table for the staged tree (nothing left to exclude but caches)."""
    path = os.path.join(stage, "blender_manifest.toml")
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    tomllib.loads(text)  # the repository's must parse
    # Drop the keys we set and the [build] table (staging already excluded the development files).
    text = re.sub(r"(?ms)^\[build\]\n.*?(?=^\[|\Z)", "", text)
    text = re.sub(r"(?ms)^(platforms|wheels)\s*=\s*\[.*?\]\s*\n", "", text)
    head, sep, tables = text.partition("\n[")
    head = (head.rstrip() + "\n\n"
            f"platforms = {_toml_list(platforms)}\n\n"
            "# The embreex and xatlas wheels for Python 3.11 and 3.13 (numpy ships with Blender).\n"
            f"wheels = {_toml_list('./wheels/' + os.path.basename(w) for w in wheel_files)}\n")
    text = head + (sep + tables if sep else "")
    text = text.rstrip() + '\n\n[build]\npaths_exclude_pattern = ["__pycache__/", "*.pyc"]\n'
    manifest = tomllib.loads(text)
    assert manifest["platforms"] == list(platforms) and len(manifest["wheels"]) == len(wheel_files)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return manifest


def build(root=ROOT, out=None, cache=None, log=print):
    """Everything :mod:`this module <build_extension>` describes; returns a :class:`Build`.

    ``root`` is the extension's source, ``out`` the folder for ``build/`` and ``dist/`` (default
    ``root``), ``cache`` the wheel cache (default ``root/wheels``).

    Raises
    ------
    BuildError
        When a manifest does not validate, a staged module imports absolutely what it may not, no
        platform has every wheel, or pip or ``blender_ext.py`` fail.
    """
    validate(root)
    wheels, missing = download_wheels(cache or os.path.join(root, "wheels"), log)
    excluded = {}
    for (platform, python), packages in missing.items():
        excluded.setdefault(platform, []).append(f"Python {python}: no {', '.join(packages)}")
    platforms = [p for p in PLATFORM_TAGS if p not in excluded]
    if not platforms:
        raise BuildError("no platform has every wheel")

    out = out or root
    stage = os.path.join(out, "build", EXTENSION_ID)
    stage_source(stage, root)
    problems = absolute_import_problems(stage)
    if problems:
        raise BuildError("imports an extension cannot make:\n" + "\n".join(problems))
    os.makedirs(os.path.join(stage, "wheels"))
    files = sorted({w for p in platforms for py in PYTHONS for w in wheels[p, py]},
                   key=os.path.basename)
    for w in files:
        shutil.copy2(w, os.path.join(stage, "wheels", os.path.basename(w)))
    manifest = write_manifest(stage, platforms, files)
    validate(stage)

    dist = os.path.join(out, "dist")
    os.makedirs(dist, exist_ok=True)
    prefix = f"{manifest['id']}-{manifest['version']}"
    for old in glob.glob(os.path.join(dist, prefix + "*.zip")):
        os.remove(old)
    blender_ext("build", "--source-dir", stage, "--output-dir", dist, "--split-platforms")
    zips = {}
    for platform in platforms:
        path = os.path.join(dist, f"{prefix}-{platform.replace('-', '_')}.zip")
        if not os.path.isfile(path):
            raise BuildError(f"blender_ext build made no {os.path.basename(path)}")
        validate(path)
        zips[platform] = path
    return Build(zips=zips, wheels={k: v for k, v in wheels.items() if k[0] in platforms},
                 excluded={p: "; ".join(r) for p, r in excluded.items()}, stage=stage)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="build-extension", description=__doc__.split("\n")[0])
    parser.add_argument("--wheels", metavar="DIR", help="wheel cache (default: wheels/)")
    args = parser.parse_args(argv)
    try:
        result = build(cache=args.wheels)
    except BuildError as exc:
        print(f"build-extension: error: {exc}", file=sys.stderr)
        return 1
    for platform, why in result.excluded.items():
        print(f"build-extension: {platform} left out ({why})")
    for platform, path in result.zips.items():
        size = os.path.getsize(path) / 2**20
        macos = macos_minimum(w for (p, _), ws in result.wheels.items() if p == platform
                              for w in ws)
        needs = f", needs macOS {macos[0]}.{macos[1]} or newer" if macos else ""
        print(f"{os.path.relpath(path, ROOT)}  {size:5.1f} MiB  ({platform}{needs})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
