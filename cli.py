"""``radiosity-bake``: bake a .blend (or the built-in demo) headless with the bpy module.

Examples::

    radiosity-bake --demo cornell -o out/cornell.blend --render out/cornell.png
    radiosity-bake room.blend -o room_baked.blend --element-size 0.1 --unshot-threshold 0.005
    radiosity-bake --demo lightmap-room -o out/room.blend --target lightmap --lightmap-density 64
"""
import argparse
import dataclasses
import json
import logging
import os
import sys

from .core.settings import BakeSettings


def _parser():
    p = argparse.ArgumentParser(prog="radiosity-bake", description=__doc__.split("\n")[0])
    p.add_argument("input", nargs="?", help=".blend file to bake (omit with --demo)")
    p.add_argument("-o", "--output", required=True, help=".blend file to write")
    p.add_argument("--demo", choices=["cornell", "lightmap-room"],
                   help="bake a built-in scene instead of a file")
    p.add_argument("--render", metavar="PNG", help="also render the baked scene with Cycles")
    p.add_argument("--selected-only", action="store_true")
    p.add_argument("--target", choices=["attribute", "refined-copy", "lightmap", "both"],
                   default=None, help="what to write: colour attributes (default), refined "
                   "copies, lightmaps, or attributes and lightmaps")
    p.add_argument("--refined-copy", action="store_true",
                   help="write results to new meshes at element resolution (= --target refined-copy)")
    p.add_argument("--material-hookup", action="store_true",
                   help="show the result in renders (Emission nodes; lightmaps: display copies "
                   "of the materials)")
    p.add_argument("--lightmap-uv", default="RadiosityLightmap",
                   help="the lightmap UV map: made with xatlas, or the mesh's own if it has one "
                   "of this name")
    p.add_argument("--lightmap-shared", action="store_true",
                   help="one lightmap image for all objects")
    p.add_argument("--lightmap-save", choices=["pack", "exr", "exr-half"], default="pack",
                   help="pack the lightmaps into the .blend or save them as OpenEXR (32-bit or "
                   "half float) beside it")
    p.add_argument("--attribute-name", default="Radiosity")
    p.add_argument("--preset", choices=["preview", "medium", "high", "production"],
                   help="quality preset; the settings below override it")
    p.add_argument("--report", metavar="JSON", help="write the bake report as JSON")
    for f in dataclasses.fields(BakeSettings):
        flag = "--" + f.name.replace("_", "-")
        if f.type in (bool, "bool"):
            p.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes", "on"),
                           default=None, metavar="BOOL")
        elif f.name in ("element_size", "patch_size", "unshot_threshold", "max_seconds",
                        "form_factor_cache_mb", "lightmap_density", "matrix_budget_mb",
                        "subdivision_threshold", "subdivision_floor"):
            p.add_argument(flag, type=float, default=None)
        elif f.name == "side_output":
            p.add_argument(flag, choices=["AUTO", "FRONT"], default=None)
        elif f.name == "solver":
            p.add_argument(flag, choices=["AUTO", "PROGRESSIVE", "GAUSS_SEIDEL", "JACOBI", "RAY_GATHER"],
                           default=None)
        elif f.name == "lightmap_content":
            p.add_argument(flag, choices=["RADIANCE", "IRRADIANCE"], default=None)
        elif f.name == "form_factor_method":
            p.add_argument(flag, choices=["HYBRID", "HEMICUBE", "MONTE_CARLO"], default=None)
        else:
            p.add_argument(flag, type=int, default=None)
    return p


def _error(message):
    print(f"radiosity-bake: error: {message}", file=sys.stderr)
    return 1


def _put_back(path, previous):
    """Undo the early save of a failed bake: the old file, or none."""
    if previous is None:
        if os.path.exists(path):
            os.remove(path)
        return
    with open(path, "wb") as fh:
        fh.write(previous)


def main(argv=None):
    args = _parser().parse_args(argv)
    if not args.input and not args.demo:
        print("radiosity-bake: give a .blend file or --demo", file=sys.stderr)
        return 2
    for path, what in ((args.output, "output"), (args.render, "render"),
                       (args.report, "report")):
        folder = os.path.dirname(os.path.abspath(path)) if path else None
        if folder and not os.path.isdir(folder):
            return _error(f"the {what} folder {folder} does not exist; nothing was baked")
        if folder and not os.access(folder, os.W_OK):
            return _error(f"the {what} folder {folder} is not writable; nothing was baked")
    import bpy  # Blender as a Python module

    import radiosity_baker
    from radiosity_baker.core.errors import RadiosityError
    from radiosity_baker.operators import demo
    from radiosity_baker.operators.api import progress_lines

    # The warnings are printed below, once: not again by the package's logger.
    logger = logging.getLogger("radiosity_baker")
    logger.addHandler(logging.NullHandler())
    logger.propagate = False

    settings = {f.name: getattr(args, f.name) for f in dataclasses.fields(BakeSettings)
                if getattr(args, f.name) is not None}
    previous = None                  # the output file's bytes, while a pre-save replaced them
    saved_early = False
    try:
        if args.demo:
            demo.DEMOS[args.demo]()
        else:
            try:
                bpy.ops.wm.open_mainfile(filepath=args.input)
            except RuntimeError as exc:
                return _error(f"cannot open {args.input}: {exc}")
        if args.render and bpy.context.scene.camera is None:
            return _error(f"--render needs a camera: scene '{bpy.context.scene.name}' has "
                          "none (add one, or leave --render out); nothing was baked")

        if args.lightmap_save != "pack":
            # OpenEXR lightmaps go to 'lightmaps/' beside the .blend written; put back what
            # was there if the bake fails.
            if os.path.exists(args.output):
                with open(args.output, "rb") as fh:
                    previous = fh.read()
            bpy.ops.wm.save_as_mainfile(filepath=str(args.output))
            saved_early = True

        progress = progress_lines("radiosity: {fraction:6.1%} {message}", every=0.05)

        report = radiosity_baker.bake(
            bpy.context.scene, progress=progress, selected_only=args.selected_only,
            output=("REFINED_COPY" if args.refined_copy
                    else (args.target or "attribute").upper().replace("-", "_")),
            attribute_name=args.attribute_name, lightmap_uv=args.lightmap_uv,
            lightmap_shared=args.lightmap_shared, lightmap_save=args.lightmap_save.upper().replace("-", "_"),
            material_hookup=args.material_hookup or bool(args.render),
            **(dict(preset=args.preset.upper()) if args.preset else {}), **settings)
    except (RadiosityError, MemoryError) as exc:
        if saved_early:
            _put_back(args.output, previous)
        if isinstance(exc, MemoryError):
            return _error("out of memory: the bake needs more than this machine has; raise "
                          "--element-size (and --patch-size) and bake again; nothing was "
                          "written")
        return _error(str(exc))
    for w in report.warnings:
        print(f"radiosity-bake: warning: {w}", file=sys.stderr)
    print(f"radiosity-bake: {report.summary()}")
    bpy.ops.wm.save_as_mainfile(filepath=str(args.output))
    print(f"radiosity-bake: saved {args.output}")
    if args.render:
        demo.render_png(bpy.context.scene, args.render)
        print(f"radiosity-bake: rendered {args.render}")
    if args.report:
        with open(args.report, "w") as fh:
            json.dump(report.as_dict(), fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
