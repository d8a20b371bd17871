"""Render the Cornell box twice — Cycles path tracing, and our baked result — for docs/.

Run: ``.venv/bin/python bench/render_comparison.py`` → docs/cornell_cycles.png (Cycles, 256 spp)
and docs/cornell.png (the baked colour attribute shown through the display hookup).
"""
import os
import time

import bpy

import radiosity_baker
from radiosity_baker.operators import demo

DOCS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs")


def main():
    radiosity_baker.register()
    demo.cornell_scene()
    scene = bpy.context.scene
    scene.cycles.samples = 256
    scene.cycles.use_denoising = False
    scene.cycles.sample_clamp_indirect = 0.0
    scene.render.resolution_x = scene.render.resolution_y = 512
    scene.view_settings.view_transform = "Standard"
    scene.render.filepath = os.path.join(DOCS, "cornell_cycles.png")
    t = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print(f"Cycles render: {time.perf_counter() - t:.1f} s")
    t = time.perf_counter()
    report = radiosity_baker.bake(material_hookup=True)
    print(f"bake: {time.perf_counter() - t:.1f} s ({report.summary()})")
    demo.render_png(scene, os.path.join(DOCS, "cornell.png"))


if __name__ == "__main__":
    main()
