"""Loading every supported format into parts that keep their appearance; clear errors."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from scenes.loading import load_mesh, mesh_from_trimesh
from scenes.mesh import MeshError

MONUMENTS = Path(__file__).resolve().parents[2] / "assets" / "monuments"


def _textured_box(colour, offset, seed):
    box = trimesh.creation.box(extents=(1, 1, 1))
    box.apply_translation(offset)
    image = np.zeros((8, 8, 3), np.uint8)
    image[:] = colour
    image[0, 0] = (0, 0, 0)  # not uniform: checks orientation is kept, not just a mean
    uv = np.random.default_rng(seed).random((len(box.vertices), 2))
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(image))
    return box, uv, image


def test_obj_with_mtl_texture(tmp_path):
    box, uv, image = _textured_box((200, 10, 10), (0, 0, 0), 0)
    path = tmp_path / "textured.obj"
    box.export(path)
    mesh = load_mesh(path)
    assert mesh.up_axis == "y" and mesh.source == str(path)
    (part,) = mesh.parts
    assert part.appearance == "texture"
    np.testing.assert_array_equal(part.texture, image)
    # Vertices may be reordered by the OBJ writer: compare per-face corner data.
    np.testing.assert_allclose(np.sort(part.triangles.reshape(-1, 3), axis=0),
                               np.sort(box.triangles.reshape(-1, 3), axis=0), atol=1e-6)
    np.testing.assert_array_equal(mesh.file_T_world, np.eye(4))


def test_obj_with_two_materials_gives_two_textured_parts(tmp_path):
    Image.fromarray(np.full((4, 4, 3), (250, 0, 0), np.uint8)).save(tmp_path / "red.png")
    Image.fromarray(np.full((4, 4, 3), (0, 0, 250), np.uint8)).save(tmp_path / "blue.png")
    (tmp_path / "two.mtl").write_text("newmtl r\nKd 1 1 1\nmap_Kd red.png\nnewmtl b\nKd 1 1 1\nmap_Kd blue.png\n")
    (tmp_path / "two.obj").write_text(
        "mtllib two.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 3 0 0\nv 3 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl r\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\nusemtl b\nf 5/1 6/2 7/3\n")
    parts = sorted(load_mesh(tmp_path / "two.obj").parts, key=lambda p: len(p.faces))
    assert [len(p.faces) for p in parts] == [1, 2]
    np.testing.assert_array_equal(parts[0].texture[0, 0], (0, 0, 250))
    np.testing.assert_array_equal(parts[1].texture[0, 0], (250, 0, 0))
    np.testing.assert_allclose(parts[0].vertices[parts[0].faces].mean(axis=(0, 1)), [8 / 3, 1 / 3, 0])


def test_multi_part_glb_keeps_distinct_textures_and_node_transforms(tmp_path):
    red, uv_red, image_red = _textured_box((220, 20, 20), (0, 0, 0), 1)
    blue, uv_blue, image_blue = _textured_box((20, 20, 220), (0, 0, 0), 2)
    scene = trimesh.Scene()
    scene.add_geometry(red, node_name="red", geom_name="red")
    moved = trimesh.transformations.translation_matrix([5.0, 0.0, 0.0])
    scene.add_geometry(blue, node_name="blue", geom_name="blue", transform=moved)
    path = tmp_path / "two.glb"
    scene.export(path)
    mesh = load_mesh(path)
    assert mesh.up_axis == "y"
    assert len(mesh.parts) == 2
    by_centre = sorted(mesh.parts, key=lambda p: p.vertices[:, 0].mean())
    np.testing.assert_allclose(by_centre[0].vertices.mean(axis=0), [0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(by_centre[1].vertices.mean(axis=0), [5, 0, 0], atol=1e-6)
    np.testing.assert_array_equal(by_centre[0].texture, image_red)
    np.testing.assert_array_equal(by_centre[1].texture, image_blue)


def test_gltf_with_separate_buffers(tmp_path):
    box = trimesh.creation.box()
    image = np.zeros((4, 4, 3), np.uint8)
    image[:] = (9, 99, 199)
    material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(image),
                                                   baseColorFactor=[255, 255, 255, 255])
    box.visual = trimesh.visual.TextureVisuals(uv=np.random.default_rng(0).random((8, 2)), material=material)
    for name, data in trimesh.Scene(box).export(file_type="gltf").items():
        (tmp_path / name).write_bytes(data)
    mesh = load_mesh(tmp_path / "model.gltf")
    assert mesh.up_axis == "y"
    (part,) = mesh.parts
    np.testing.assert_array_equal(part.texture, image)
    np.testing.assert_allclose(np.sort(part.vertices, axis=0), np.sort(box.vertices, axis=0))


def test_tinted_base_colour_factor_is_applied_grey_one_ignored(tmp_path):
    image = np.full((2, 2, 3), 200, np.uint8)
    for factor, expected in (([255, 128, 0, 255], (200, 100, 0)), ([102, 102, 102, 255], (200, 200, 200))):
        box = trimesh.creation.box()
        material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(image),
                                                       baseColorFactor=factor)
        box.visual = trimesh.visual.TextureVisuals(uv=np.zeros((8, 2)), material=material)
        trimesh.Scene(box).export(tmp_path / "tint.glb")
        np.testing.assert_allclose(load_mesh(tmp_path / "tint.glb").parts[0].texture[0, 0], expected, atol=1)


def test_ply_vertex_colours_and_off_stl_plain(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=1)
    colours = np.random.default_rng(3).integers(0, 255, (len(sphere.vertices), 4)).astype(np.uint8)
    colours[:, 3] = 255
    sphere.visual = trimesh.visual.ColorVisuals(sphere, vertex_colors=colours)
    sphere.export(tmp_path / "coloured.ply")
    mesh = load_mesh(tmp_path / "coloured.ply")
    assert mesh.up_axis == "z"
    (part,) = mesh.parts
    assert part.appearance == "vertex_colors"
    np.testing.assert_array_equal(part.vertex_colors, colours[:, :3])
    np.testing.assert_allclose(part.vertices, sphere.vertices)
    for suffix in ("off", "stl"):
        plain = trimesh.creation.box(extents=(2, 3, 4))
        plain.export(tmp_path / f"plain.{suffix}")
        mesh = load_mesh(tmp_path / f"plain.{suffix}", up_axis="x")
        assert mesh.up_axis == "x"
        part = mesh.parts[0]
        assert part.appearance == "face_colors" and len(part.face_colors) == len(part.faces)
        np.testing.assert_allclose(mesh.bounds()[1] - mesh.bounds()[0], [2, 3, 4])


def test_face_colours_kept(tmp_path):
    box = trimesh.creation.box()
    colours = np.tile([[10, 200, 30, 255]], (len(box.faces), 1)).astype(np.uint8)
    colours[0] = (250, 1, 2, 255)
    box.visual = trimesh.visual.ColorVisuals(box, face_colors=colours)
    part = mesh_from_trimesh(box).parts[0]
    assert part.appearance == "face_colors"
    np.testing.assert_array_equal(part.face_colors, colours[:, :3])


def test_missing_and_unreadable_files_name_the_file(tmp_path):
    with pytest.raises(MeshError, match=r"nope\.obj: mesh file not found"):
        load_mesh(tmp_path / "nope.obj")
    garbage = tmp_path / "garbage.glb"
    garbage.write_bytes(b"this is not a gltf file at all")
    with pytest.raises(MeshError, match="garbage.glb"):
        load_mesh(garbage)


def test_file_without_faces_names_the_file(tmp_path):
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(MeshError, match=r"points\.obj.*no triangle faces"):
        load_mesh(path)


def test_nan_vertices_name_the_file(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(MeshError, match=r"nan\.obj.*NaN or infinite"):
        load_mesh(path)


def test_shared_monument_keeps_its_textures_and_node_transform():
    mesh = load_mesh(MONUMENTS / "0ad_romans_triumphal_arch.glb")
    assert len(mesh.parts) == 2 and all(p.appearance == "texture" for p in mesh.parts)
    shapes = {p.texture.shape for p in mesh.parts}
    assert shapes == {(512, 512, 3), (1024, 512, 3)}
    raw = trimesh.load(MONUMENTS / "0ad_romans_triumphal_arch.glb", force="scene", process=False)
    np.testing.assert_allclose(np.concatenate(mesh.bounds()), raw.bounds.reshape(-1), atol=1e-6)


def test_mesh_part_validation_names_the_part():
    from scenes.mesh import MeshPart

    vertices = np.eye(3)
    faces = np.array([[0, 1, 2]])
    with pytest.raises(MeshError, match="'wall'.*out of range"):
        MeshPart(vertices=vertices, faces=np.array([[0, 1, 3]]), name="wall", face_colors=np.zeros((1, 3)))
    with pytest.raises(MeshError, match="'wall'.*exactly one"):
        MeshPart(vertices=vertices, faces=faces, name="wall", face_colors=np.zeros((1, 3)),
                 vertex_colors=np.zeros((3, 3)))
    with pytest.raises(MeshError, match="'wall'.*uv"):
        MeshPart(vertices=vertices, faces=faces, name="wall", uv=np.zeros((2, 2)), texture=np.zeros((2, 2, 3)))
    with pytest.raises(MeshError, match="'wall'.*NaN or infinite"):
        MeshPart(vertices=np.array([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]]), faces=faces, name="wall",
                 face_colors=np.zeros((1, 3)))
