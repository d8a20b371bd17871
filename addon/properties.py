"""Scene settings (``scene.radiosity``), defined once and reused as operator overrides."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core.settings import PRESETS, BakeSettings

_DEFAULT = BakeSettings()


def setting_props():
    """name → property; the same definitions serve the scene's PropertyGroup and the operator."""
    return {
        "element_size": FloatProperty(
            name="Element Size", description="Largest element edge (0 = automatic: scene size / 20)",
            default=0.0, min=0.0, soft_max=10.0, subtype="DISTANCE", unit="LENGTH"),
        "patch_size": FloatProperty(
            name="Patch Size", description="Largest shooting patch edge (0 = 2 × element size)",
            default=0.0, min=0.0, soft_max=10.0, subtype="DISTANCE", unit="LENGTH"),
        "visibility_samples": IntProperty(
            name="Visibility Samples", description="Shadow rays per receiver and patch where a "
            "shadow boundary is found (4 elsewhere)", default=_DEFAULT.visibility_samples, min=1, max=256),
        "light_samples": IntProperty(
            name="Light Samples", description="Shadow rays per receiver for area lights and soft "
            "point, spot and sun lights, emitting surfaces and window portals",
            default=_DEFAULT.light_samples, min=1, max=1024),
        "world_samples": IntProperty(
            name="World Samples", description="Rays per receiver for the World's light from "
            "directions no portal covers (mark windows with Portal area lights: less noise)",
            default=_DEFAULT.world_samples, min=1, max=16384),
        "auto_portals": BoolProperty(
            name="Find Windows", description="Under world light, make holes in flat surfaces "
            "(windows cut in walls) portals, unless the scene has Portal lights",
            default=_DEFAULT.auto_portals),
        "unshot_threshold": FloatProperty(
            name="Stop at Unshot", description="Stop when the unshot energy falls below this "
            "fraction of the emitted energy", default=_DEFAULT.unshot_threshold * 100, min=0.001,
            max=50.0, subtype="PERCENTAGE"),
        "max_depth": IntProperty(
            name="Split Depth", description="Times an element may be split in four where "
            "the light changes fast (shadow edges, contact lines); 0 keeps a uniform mesh",
            default=_DEFAULT.max_depth, min=0, max=6),
        "subdivision_threshold": FloatProperty(
            name="Split Threshold", description="Split an element when its corners' "
            "brightness differs by more than this share of its brightest corner (and by more "
            "than the floor below)", default=_DEFAULT.subdivision_threshold * 100, min=1.0,
            max=100.0, subtype="PERCENTAGE"),
        "subdivision_floor": FloatProperty(
            name="Split Floor", description="Split only where the corners also differ by more "
            "than this share of the scene's mean brightness, so dark corners do not over-refine",
            default=_DEFAULT.subdivision_floor * 100, min=0.0, max=100.0, subtype="PERCENTAGE"),
        "element_budget": IntProperty(
            name="Element Budget", description="Most elements subdivision may create (largest "
            "differences first)", default=_DEFAULT.element_budget, min=1),
        "form_factor_method": EnumProperty(
            name="Form Factors", description="How the light exchanged between surfaces is computed",
            items=[("HYBRID", "Hybrid (Analytic)", "Exact point-to-polygon form factors with "
                    "ray-cast shadows (Baum et al. 1989): accurate near surfaces"),
                   ("HEMICUBE", "Hemicube", "Rays through a hemicube's cells at each shooting "
                    "patch (Cohen & Greenberg 1985): the historical baseline"),
                   ("MONTE_CARLO", "Monte Carlo", "Stratified point-to-area sampling of each "
                    "shooting patch")], default=_DEFAULT.form_factor_method),
        "hemicube_resolution": IntProperty(
            name="Hemicube Resolution", description="Cells along a hemicube's top face (even)",
            default=_DEFAULT.hemicube_resolution, min=2, max=1024, step=2),
        "solver": EnumProperty(
            name="Solver", description="How the light is spread once the form factors are known",
            items=[("AUTO", "Automatic", "Gauss-Seidel where the full matrix fits the memory "
                    "budget, ray gathering otherwise"),
                   ("PROGRESSIVE", "Progressive", "Shoot the brightest patches first (Cohen et "
                    "al. 1988): cost follows the patches, memory stays small"),
                   ("GAUSS_SEIDEL", "Gauss-Seidel", "Gather with the full matrix, updating in "
                    "place: for small scenes"),
                   ("JACOBI", "Jacobi", "Gather with the full matrix, all receivers at once"),
                   ("RAY_GATHER", "Ray Gather", "Lamps and emitters shoot once with analytic "
                    "form factors, then every vertex gathers through rays cast once: cost "
                    "linear in the scene, for large scenes and fast previews")],
            default=_DEFAULT.solver),
        "overshoot": BoolProperty(
            name="Overshoot", description="Shoot the light each patch is still expected to "
            "receive too (bright interiors converge in far fewer shots)",
            default=_DEFAULT.overshoot),
        "matrix_budget_mb": FloatProperty(
            name="Matrix Memory", description="Memory the full-matrix solvers may use, "
            "in MB; Automatic picks ray gathering above it", default=_DEFAULT.matrix_budget_mb,
            min=0.0, soft_max=8192.0, precision=0),
        "max_shots": IntProperty(name="Max Shots", description="Hard limit on patches shot",
                                 default=_DEFAULT.max_shots, min=1),
        "max_seconds": FloatProperty(name="Time Limit", description="Hard limit on the solve's "
                                     "time", default=_DEFAULT.max_seconds, min=1.0,
                                     subtype="TIME_ABSOLUTE", precision=0),
        "side_output": EnumProperty(
            name="Shown Side", description="Which side of each face the result shows",
            items=[("AUTO", "Auto", "Each face shows its normal side, or its back side where only "
                    "that is lit (a floor with flipped normals still shows the room's light)"),
                   ("FRONT", "Normal Side", "Each face shows the side its normal points to, as "
                    "Cycles' bake does")], default=_DEFAULT.side_output),
        "skip_degenerate": BoolProperty(
            name="Skip Degenerate Faces", description="Skip zero-area faces with a warning "
            "instead of refusing the bake", default=_DEFAULT.skip_degenerate),
        "selected_only": BoolProperty(
            name="Selected Only", description="Write results only to the selected objects (the "
            "whole scene still takes part in the lighting)", default=False),
        "output": EnumProperty(
            name="Output", description="Where the result goes",
            items=[("ATTRIBUTE", "Color Attribute", "A color attribute on each baked mesh"),
                   ("REFINED_COPY", "Refined Copy", "New meshes at element resolution in a "
                    "'Radiosity Results' collection (for coarse meshes)"),
                   ("LIGHTMAP", "Lightmap", "Float images on a lightmap UV layer (xatlas): "
                    "shadows as sharp as the texels, on meshes of any coarseness"),
                   ("BOTH", "Attribute + Lightmap", "Color attributes and lightmaps")],
            default="ATTRIBUTE"),
        "lightmap_density": FloatProperty(
            name="Texels per Metre", description="Lightmap resolution on the surfaces (an "
            "object's 'radiosity_lightmap_density' custom property overrides it)",
            default=_DEFAULT.lightmap_density, min=0.5, soft_max=512.0, precision=1),
        "lightmap_padding": IntProperty(
            name="Padding", description="Texels between lightmap charts, filled by dilation so "
            "filtering shows no seams", default=_DEFAULT.lightmap_padding, min=1, max=64),
        "lightmap_supersampling": IntProperty(
            name="Texel Samples", description="Sample points jittered over each texel "
            "(anti-aliased shadow edges)", default=_DEFAULT.lightmap_supersampling, min=1, max=64),
        "lightmap_samples": IntProperty(
            name="Shadow Rays", description="Shadow rays per texel and light with a "
            "size (smooth penumbrae)", default=_DEFAULT.lightmap_samples, min=1, max=4096),
        "lightmap_max_size": IntProperty(
            name="Max Size", description="Largest lightmap side in texels",
            default=_DEFAULT.lightmap_max_size, min=16, max=65536),
        "lightmap_content": EnumProperty(
            name="Content", description="What the lightmap texels hold",
            items=[("RADIANCE", "Light × Surface", "The surface's exitant light, as Cycles' "
                    "Combined bake (shown through an Emission shader)"),
                   ("IRRADIANCE", "Light Only", "The light arriving, without the surface's "
                    "colour: shown multiplied with the base colour (or its texture), so texture "
                    "detail stays sharp")], default=_DEFAULT.lightmap_content),
        "lightmap_uv": StringProperty(
            name="UV Map", description="The lightmap UV map: made with xatlas (and reused while "
            "the mesh is unchanged), or the mesh's own UV map if it has one of this name",
            default="RadiosityLightmap"),
        "lightmap_shared": BoolProperty(
            name="One Shared Image", description="Pack every object into one lightmap atlas "
            "instead of one image per object", default=False),
        "lightmap_save": EnumProperty(
            name="Store", description="Where the lightmap images go",
            items=[("PACK", "Pack into .blend", "OpenEXR data packed into the .blend file"),
                   ("EXR", "OpenEXR beside .blend", "32-bit float files in a 'lightmaps' folder "
                    "next to the saved .blend (packed when the file is not saved yet)"),
                   ("EXR_HALF", "Half-Float OpenEXR beside .blend", "As OpenEXR, at half the "
                    "size (16-bit floats: about 3 significant digits)")], default="PACK"),
        "attribute_name": StringProperty(name="Attribute", description="Name of the color "
                                         "attribute the bake writes", default="Radiosity"),
        "material_hookup": BoolProperty(
            name="Show in Renders", description="Show the baked light in the viewport and "
            "renders: Attribute → Emission nodes (and a new active Material Output), or for "
            "lightmaps object-level display copies of the materials; Clear removes them",
            default=False),
    }


def core_settings(values):
    """A :class:`BakeSettings` from a mapping of the properties above (UI units converted)."""
    return BakeSettings(
        element_size=values["element_size"] or None,
        patch_size=values["patch_size"] or None,
        visibility_samples=int(values["visibility_samples"]),
        light_samples=int(values["light_samples"]),
        world_samples=int(values["world_samples"]),
        auto_portals=bool(values["auto_portals"]),
        unshot_threshold=float(values["unshot_threshold"]) / 100.0,
        max_shots=int(values["max_shots"]),
        max_seconds=float(values["max_seconds"]),
        side_output=values["side_output"],
        skip_degenerate=bool(values["skip_degenerate"]),
        max_depth=int(values["max_depth"]),
        subdivision_threshold=float(values["subdivision_threshold"]) / 100.0,
        subdivision_floor=float(values["subdivision_floor"]) / 100.0,
        element_budget=int(values["element_budget"]),
        form_factor_method=values["form_factor_method"],
        hemicube_resolution=int(values["hemicube_resolution"]) // 2 * 2 or 2,
        solver=values["solver"],
        overshoot=bool(values["overshoot"]),
        matrix_budget_mb=float(values["matrix_budget_mb"]),
        lightmap_density=float(values["lightmap_density"]),
        lightmap_padding=int(values["lightmap_padding"]),
        lightmap_supersampling=int(values["lightmap_supersampling"]),
        lightmap_samples=int(values["lightmap_samples"]),
        lightmap_max_size=int(values["lightmap_max_size"]),
        lightmap_content=values["lightmap_content"],
    )


#: Settings given in percent in the UI and as fractions in BakeSettings.
_PERCENT = ("unshot_threshold", "subdivision_threshold", "subdivision_floor")


def apply_preset(props, name):
    """Set the scene settings ``props`` to preset ``name`` of :data:`PRESETS` (UI units)."""
    for key, value in PRESETS[name][2].items():
        setattr(props, key, value * 100.0 if key in _PERCENT else value)


class RADIOSITY_PG_settings(bpy.types.PropertyGroup):
    """Radiosity Baker settings of a scene."""

    __annotations__ = dict(
        setting_props(),
        last_report=StringProperty(name="Last Report", description="The last bake's report "
                                   "(JSON)", default=""),
        live_preview=BoolProperty(
            name="Live Preview", description="Show the light converging in the viewport while "
            "the bake runs (Solid shading with Attribute colours); the preview is replaced by "
            "the result, or removed when the bake is cancelled", default=True),
        keep_partial=BoolProperty(
            name="Keep Partial on Cancel", description="When the bake is cancelled with Esc, "
            "keep the partial result as the color attribute (one undo step) instead of "
            "leaving the scene as it was", default=False))


classes = (RADIOSITY_PG_settings,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.radiosity = bpy.props.PointerProperty(type=RADIOSITY_PG_settings)


def unregister():
    del bpy.types.Scene.radiosity
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
