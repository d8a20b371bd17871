"""Reading Blender materials into reflectance, emitted radiance and diffuse transmittance (real bpy
node trees)."""
import bpy
import numpy as np

from radiosity_baker.operators.adapter import DEFAULT_REFLECTANCE, read_material


def _material(build):
    mat = bpy.data.materials.new("M")
    if mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(build(tree), out.inputs["Surface"])
    return mat


def _principled(tree, base=(0.8, 0.4, 0.2), metallic=0.0, emission=(0, 0, 0), strength=0.0):
    n = tree.nodes.new("ShaderNodeBsdfPrincipled")
    n.inputs["Base Color"].default_value = (*base, 1)
    n.inputs["Metallic"].default_value = metallic
    n.inputs["Emission Color"].default_value = (*emission, 1)
    n.inputs["Emission Strength"].default_value = strength
    return n.outputs["BSDF"]


def test_principled_base_metallic_and_emission(fresh_blend):
    rho, le, tau, problem = read_material(_material(lambda t: _principled(
        t, metallic=0.25, emission=(1.0, 0.5, 0.0), strength=4.0)))
    assert np.allclose(rho, np.array([0.8, 0.4, 0.2]) * 0.75)
    assert np.allclose(le, [4.0, 2.0, 0.0])
    assert not tau.any()
    assert problem is None


def test_mix_and_add_of_diffuse_and_emission(fresh_blend):
    def build(tree):
        d = tree.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1)
        e = tree.nodes.new("ShaderNodeEmission")
        e.inputs["Color"].default_value = (1, 1, 1, 1)
        e.inputs["Strength"].default_value = 2.0
        mix = tree.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.25
        tree.links.new(d.outputs[0], mix.inputs[1])
        tree.links.new(e.outputs[0], mix.inputs[2])
        add = tree.nodes.new("ShaderNodeAddShader")
        d2 = tree.nodes.new("ShaderNodeBsdfDiffuse")
        d2.inputs["Color"].default_value = (0.1, 0.2, 0.3, 1)
        tree.links.new(mix.outputs[0], add.inputs[0])
        tree.links.new(d2.outputs[0], add.inputs[1])
        return add.outputs[0]
    rho, le, tau, problem = read_material(_material(build))
    assert np.allclose(rho, [0.75 * 0.5 + 0.1, 0.75 * 0.5 + 0.2, 0.75 * 0.5 + 0.3])
    assert not tau.any()
    assert np.allclose(le, [0.5, 0.5, 0.5])
    assert problem is None


def test_unreadable_shader_falls_back_and_says_so(fresh_blend):
    mat = _material(lambda t: t.nodes.new("ShaderNodeBsdfGlass").outputs[0])
    mat.diffuse_color = (0.3, 0.6, 0.9, 1)
    rho, le, tau, problem = read_material(mat)
    assert np.allclose(rho, [0.3, 0.6, 0.9]) and not le.any() and not tau.any()
    assert "cannot read" in problem


def test_texture_driven_colour_is_reported(fresh_blend):
    def build(tree):
        out = _principled(tree)
        tex = tree.nodes.new("ShaderNodeTexChecker")
        tree.links.new(tex.outputs["Color"], out.node.inputs["Base Color"])
        return out
    rho, _, _, problem = read_material(_material(build))
    assert "Base Color" in problem
    assert np.allclose(rho, [0.8, 0.4, 0.2])


def test_no_material_is_cycles_default_grey(fresh_blend):
    rho, le, tau, problem = read_material(None)
    assert np.allclose(rho, DEFAULT_REFLECTANCE) and not le.any() and not tau.any()
    assert problem is None


def test_principled_transmission_is_not_translucency(fresh_blend):
    # Its transmission lobe is specular (glass): it removes diffuse reflection, adds no τ.
    def build(tree):
        out = _principled(tree)
        out.node.inputs["Transmission Weight"].default_value = 0.5
        return out
    rho, _, tau, problem = read_material(_material(build))
    assert np.allclose(rho, np.array([0.8, 0.4, 0.2]) * 0.5) and not tau.any()
    assert problem is None


def test_translucent_bsdf_is_diffuse_transmission(fresh_blend):
    def build(tree):
        n = tree.nodes.new("ShaderNodeBsdfTranslucent")
        n.inputs["Color"].default_value = (0.7, 0.5, 0.3, 1)
        return n.outputs[0]
    rho, le, tau, problem = read_material(_material(build))
    assert not rho.any() and not le.any()
    assert np.allclose(tau, [0.7, 0.5, 0.3])
    assert problem is None


def test_mix_of_diffuse_and_translucent_as_a_lampshade(fresh_blend):
    import scenes
    mat = scenes.translucent_material("Shade", (0.8, 0.6, 0.4), (0.6, 0.5, 0.2), fac=0.25)
    rho, le, tau, problem = read_material(mat)
    assert np.allclose(rho, np.array([0.8, 0.6, 0.4]) * 0.75)
    assert np.allclose(tau, np.array([0.6, 0.5, 0.2]) * 0.25)
    assert not le.any() and problem is None


def test_scattering_all_light_is_scaled_down_and_named(fresh_blend):
    import radiosity_baker
    import scenes
    # Add Shader: ρ + τ = (1.3, 0.9, 1.0) — the red and blue bands scatter everything or more.
    def build(tree):
        d = tree.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.8, 0.5, 0.5, 1)
        t = tree.nodes.new("ShaderNodeBsdfTranslucent")
        t.inputs["Color"].default_value = (0.5, 0.4, 0.5, 1)
        add = tree.nodes.new("ShaderNodeAddShader")
        tree.links.new(d.outputs[0], add.inputs[0])
        tree.links.new(t.outputs[0], add.inputs[1])
        return add.outputs[0]
    mat = _material(build)
    rho, _, tau, problem = read_material(mat)
    assert np.allclose(rho + tau, [0.999, 0.9, 0.999])
    assert np.allclose(rho / tau, [0.8 / 0.5, 0.5 / 0.4, 0.5 / 0.5])   # the split is kept
    assert "reflectance + transmittance ≥ 1" in problem
    # The bake accepts it and names the material in its report.
    mat.name = "Overbright"
    objects = scenes.room(resolution=2)
    objects[0].data.materials[0] = mat
    scenes.add_light("POINT", (1.0, 1.0, 1.0), energy=20.0)
    report = radiosity_baker.bake()
    assert any("'Overbright'" in w and "transmittance ≥ 1" in w for w in report.warnings)


def test_unread_materials_are_named_in_the_bake_report(fresh_blend):
    import radiosity_baker
    import scenes
    objects = scenes.room(resolution=2)
    # (A Glass BSDF was the example here; it is read now, as a pane: test_user_files.)
    skin = _material(lambda t: t.nodes.new("ShaderNodeSubsurfaceScattering").outputs[0])
    skin.name = "Skin"
    objects[0].data.materials[0] = skin
    scenes.add_light("POINT", (1.0, 1.0, 1.0), energy=20.0)
    report = radiosity_baker.bake()
    assert any("'Skin'" in w and "cannot read" in w for w in report.warnings)
