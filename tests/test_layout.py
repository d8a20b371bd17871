"""The package layout: core never imports bpy; the add-on registers in a plain bpy Python."""
import subprocess
import sys


def test_importing_core_leaves_bpy_out():
    code = ("import sys, radiosity_baker.core, radiosity_baker.core.solver, "
            "radiosity_baker.core.pipeline, radiosity_baker.core.lightmap; print('bpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_register_in_plain_bpy_registers_operators():
    code = ("import bpy, radiosity_baker; radiosity_baker.register(); "
            "print(hasattr(bpy.ops.radiosity, 'bake'), hasattr(bpy.ops.radiosity, 'clear'), "
            "hasattr(bpy.types.Scene, 'radiosity'), 'RADIOSITY_PT_render' in dir(bpy.types)); "
            "radiosity_baker.unregister(); print(hasattr(bpy.types.Scene, 'radiosity'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    lines = out.stdout.strip().splitlines()
    assert lines[-2] == "True True True True"
    assert lines[-1] == "False"
