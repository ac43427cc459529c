"""Export to BVH, read back by a BVH library from PyPI (``bvhio``): every joint's world position at
every frame is the project's forward kinematics of the same motion."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from globaldiff.export import ExportSettings, prepare_motion, write_bvh
from globaldiff.kinematics import SMPLX_JOINT_NAMES, Skeleton

bvhio = pytest.importorskip("bvhio")


def _motion(frames: int = 12, seed: int = 0):
    rng = np.random.default_rng(seed)
    poses = 0.4 * rng.standard_normal((frames, 165)).astype(np.float32)
    trans = (np.array([0.3, 0.9, -0.2]) + 0.05 * rng.standard_normal((frames, 3))).astype(
        np.float32
    )
    rest = Skeleton.smplx().rest_joints.numpy() * 1.07  # another body than the neutral one
    return poses, trans, rest


def _fk(poses, trans, rest) -> np.ndarray:
    from globaldiff.kinematics import axis_angle_to_matrix

    rotations = axis_angle_to_matrix(torch.from_numpy(poses).double().reshape(len(poses), 55, 3))
    skeleton = Skeleton.smplx(torch.from_numpy(np.asarray(rest, dtype=np.float64)))
    return skeleton.positions_from_local(rotations, torch.from_numpy(trans).double()).numpy()


def _bvh_positions(path, frames: int) -> np.ndarray:
    root = bvhio.readAsHierarchy(str(path))
    joints = {joint.Name: joint for joint, _, _ in root.layout()}
    out = np.zeros((frames, 55, 3))
    for frame in range(frames):
        root.loadPose(frame)
        for k, name in enumerate(SMPLX_JOINT_NAMES):
            out[frame, k] = np.asarray(joints[name].PositionWorld)
    return out


@pytest.mark.parametrize("units", ["m", "cm"])
def test_bvh_joints_are_the_projects_forward_kinematics(tmp_path, units):
    poses, trans, rest = _motion()
    motion = prepare_motion(poses, trans, rest, 30.0, ExportSettings(units=units))
    path = write_bvh(tmp_path / "motion.bvh", motion, units)
    text = path.read_text()
    assert "Frame Time: 0.03333333" in text and "Frames: 12" in text
    scale = 100.0 if units == "cm" else 1.0
    read = _bvh_positions(path, 12) / scale
    np.testing.assert_allclose(read, _fk(poses, trans, rest), atol=1e-4, rtol=0)


def test_root_modes_place_the_body(tmp_path):
    poses, trans, rest = _motion()
    fk = _fk(poses, trans, rest)
    inplace = prepare_motion(poses, trans, rest, 30.0, ExportSettings(root="inplace", units="m"))
    read = _bvh_positions(write_bvh(tmp_path / "inplace.bvh", inplace, "m"), 12)
    np.testing.assert_allclose(
        read[:, 0, [0, 2]], np.repeat(rest[None, 0, [0, 2]], 12, 0), atol=1e-4
    )
    np.testing.assert_allclose(read[:, :, 1], fk[:, :, 1], atol=1e-4)  # the height is kept
    ground = prepare_motion(poses, trans, rest, 30.0, ExportSettings(root="ground", units="m"))
    read = _bvh_positions(write_bvh(tmp_path / "ground.bvh", ground, "m"), 12)
    np.testing.assert_allclose(read[0, 0, [0, 2]], 0.0, atol=1e-4)
    assert read[0, [7, 8, 10, 11], 1].min() == pytest.approx(0.0, abs=1e-4)
    np.testing.assert_allclose(read - read[:, :1], fk - fk[:, :1], atol=1e-4)  # a rigid shift


def test_frame_range_and_resampling(tmp_path):
    poses, trans, rest = _motion(frames=31)
    cut = prepare_motion(poses, trans, rest, 30.0, ExportSettings(start=5, stop=15, units="m"))
    read = _bvh_positions(write_bvh(tmp_path / "cut.bvh", cut, "m"), 10)
    np.testing.assert_allclose(read, _fk(poses, trans, rest)[5:15], atol=1e-4)
    slow = prepare_motion(poses, trans, rest, 30.0, ExportSettings(fps=15, units="m"))
    assert slow.fps == 15 and len(slow.rotations) == 16
    assert "Frame Time: 0.06666667" in write_bvh(tmp_path / "slow.bvh", slow, "m").read_text()
    with pytest.raises(ValueError, match="selects no frames"):
        prepare_motion(poses, trans, rest, 30.0, ExportSettings(start=40))
    with pytest.raises(ValueError, match="root must be one of"):
        ExportSettings(root="floor")


def test_the_command_exports_files_and_folders_and_names_every_bad_file(tmp_path, capsys):
    from globaldiff.cli.export import main
    from globaldiff.data.beat2 import save_beat2_motion

    poses, trans, _ = _motion()
    for name in ("2_scott_0_1_1", "2_scott_0_2_2"):
        save_beat2_motion(tmp_path / "in" / f"{name}.npz", poses, trans)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "junk.npz").write_bytes(b"not an npz")
    np.savez(tmp_path / "bad" / "keys.npz", poses=poses)
    code = main([str(tmp_path / "in"), str(tmp_path / "bad"), "--out", str(tmp_path / "out"),
                 "--no-progress"])  # fmt: skip
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 2, lines
    assert "junk.npz" in lines[0] and "keys.npz" in lines[1] and "missing keys" in lines[1]
    assert not (tmp_path / "out").exists()  # nothing written while any input is bad
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--units", "m",
                 "--frames", "2:10", "--no-progress"]) == 0  # fmt: skip
    written = sorted((tmp_path / "out").glob("*.bvh"))
    assert [p.stem for p in written] == ["2_scott_0_1_1", "2_scott_0_2_2"]
    read = _bvh_positions(written[0], 8)
    np.testing.assert_allclose(read, _fk(poses, trans, Skeleton.smplx().rest_joints.numpy())[2:10],
                               atol=1e-4)  # fmt: skip
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "both"), "--format", "bvh,glb",
                 "--no-progress"]) == 0  # fmt: skip
    assert sorted(p.name for p in (tmp_path / "both").iterdir()) == [
        "2_scott_0_1_1.bvh", "2_scott_0_1_1.glb", "2_scott_0_2_2.bvh", "2_scott_0_2_2.glb",
    ]  # fmt: skip
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "o2"), "--format", "fbx"]) == 2
    assert "unknown formats ['fbx']" in capsys.readouterr().err


def test_the_speakers_own_body_from_a_rest_joint_table(tmp_path):
    """``--rest-joints <table>``: each file is posed on its speaker's rest joints (its BEAT2 id,
    or ``--speaker``); a speaker missing from the table is that file's one error line."""
    from globaldiff.cli.export import main
    from globaldiff.data.beat2 import save_beat2_motion

    poses, trans, rest = _motion()
    np.savez(tmp_path / "rest.npz", **{"2": rest, "4": rest * 0.9})
    save_beat2_motion(tmp_path / "in" / "2_scott_0_1_1.npz", poses, trans)
    table = ["--rest-joints", str(tmp_path / "rest.npz"), "--units", "m", "--no-progress"]
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "a"), *table]) == 0
    read = _bvh_positions(tmp_path / "a" / "2_scott_0_1_1.bvh", 12)
    np.testing.assert_allclose(read, _fk(poses, trans, rest), atol=1e-4)
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "b"), *table, "--speaker", "4"]) == 0
    read = _bvh_positions(tmp_path / "b" / "2_scott_0_1_1.bvh", 12)
    np.testing.assert_allclose(read, _fk(poses, trans, rest * 0.9), atol=1e-4)
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "c"), *table, "--speaker", "7"]) == 2


def _glb_positions(path) -> tuple[np.ndarray, dict]:
    """World positions of the joint nodes at each keyframe of a .glb, read with pygltflib and
    composed here (parent world @ T(translation) @ R(rotation)): not the exporter's code."""
    pygltflib = pytest.importorskip("pygltflib")
    from scipy.spatial.transform import Rotation

    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()

    def read(index: int, width: int) -> np.ndarray:
        accessor = gltf.accessors[index]
        view = gltf.bufferViews[accessor.bufferView]
        raw = blob[view.byteOffset : view.byteOffset + view.byteLength]
        return np.frombuffer(raw, dtype="<f4").reshape(-1, width)

    animation = gltf.animations[0]
    frames = gltf.accessors[animation.samplers[0].input].count
    rotation = {n: np.tile([0.0, 0, 0, 1], (frames, 1)) for n in range(len(gltf.nodes))}
    translation = {n: np.tile(node.translation, (frames, 1)) for n, node in enumerate(gltf.nodes)}
    for channel in animation.channels:
        sampler = animation.samplers[channel.sampler]
        values = read(sampler.output, 4 if channel.target.path == "rotation" else 3)
        (rotation if channel.target.path == "rotation" else translation)[channel.target.node] = (
            values
        )
    world = np.zeros((frames, len(gltf.nodes), 3))
    world_rot = [None] * len(gltf.nodes)

    def visit(n: int, parent: int | None) -> None:
        local = Rotation.from_quat(rotation[n])
        if parent is None:
            world[:, n], world_rot[n] = translation[n], local
        else:
            world[:, n] = world[:, parent] + world_rot[parent].apply(translation[n])
            world_rot[n] = world_rot[parent] * local
        for child in gltf.nodes[n].children or []:
            visit(child, n)

    visit(gltf.scenes[0].nodes[0], None)
    return world, {"gltf": gltf, "read": read, "frames": frames}


def test_glb_joints_are_the_projects_forward_kinematics_and_carry_the_expressions(tmp_path):
    from globaldiff.export import write_glb

    poses, trans, rest = _motion()
    expressions = np.random.default_rng(3).standard_normal((12, 100)).astype(np.float32)
    motion = prepare_motion(poses, trans, rest, 30.0, ExportSettings(root="ground"), expressions)
    world, glb = _glb_positions(write_glb(tmp_path / "motion.glb", motion))
    fk = _fk(poses, trans, rest)
    np.testing.assert_allclose(world - world[:, :1], fk - fk[:, :1], atol=1e-4)  # the pose
    assert world[0, [7, 8, 10, 11], 1].min() == pytest.approx(0.0, abs=1e-4)  # on the floor
    gltf = glb["gltf"]
    assert [n.name for n in gltf.nodes] == list(SMPLX_JOINT_NAMES)
    assert len(gltf.skins[0].joints) == 55 and glb["frames"] == 12
    extras = gltf.animations[0].extras["flame_expressions"]
    read = glb["read"](extras["accessor"], 1).reshape(extras["frames"], extras["coefficients"])
    np.testing.assert_allclose(read, expressions, atol=1e-6)


def test_the_khronos_validator_finds_no_error_in_a_glb(tmp_path):
    """The reference glTF validator (npm ``gltf-validator``, which .ci/run installs into
    .ci/node): 0 errors, 0 warnings."""
    from globaldiff.export import write_glb

    poses, trans, rest = _motion()
    path = write_glb(tmp_path / "motion.glb", prepare_motion(
        poses, trans, rest, 30.0, ExportSettings(), np.zeros((12, 100), np.float32)
    ))  # fmt: skip
    issues = _validate_glb(path)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def _blender_python():
    """Blender as a Python module (PyPI ``bpy`` 4.2 LTS) in a venv of its own: the one .ci/run
    makes in .ci/bpy, or ``GLOBALDIFF_BLENDER_PYTHON``."""
    import os
    from pathlib import Path

    given = os.environ.get("GLOBALDIFF_BLENDER_PYTHON")
    path = Path(given) if given else Path(__file__).parents[1] / ".ci" / "bpy" / "bin" / "python"
    if not path.is_file():
        pytest.skip(
            f"no Blender Python at {path} (python -m venv .ci/bpy && .ci/bpy/bin/pip install bpy==4.2.0)"
        )
    return path


@pytest.mark.parametrize("kind", ["bvh", "glb"])
def test_blender_imports_the_export_with_the_projects_forward_kinematics(tmp_path, kind):
    """Real Blender imports the file as a user does: 55 bones, every frame, and both wrists and
    two fingertips where the project's FK puts them (Blender's z-up axes mapped back) to 1e-3 m."""
    import json
    import subprocess
    from pathlib import Path

    from globaldiff.export import write_glb

    python = _blender_python()
    poses, trans, rest = _motion()
    motion = prepare_motion(poses, trans, rest, 30.0, ExportSettings(units="m"))
    path = (write_bvh(tmp_path / "m.bvh", motion, "m") if kind == "bvh"
            else write_glb(tmp_path / "m.glb", motion))  # fmt: skip
    names = ["left_wrist", "right_wrist", "left_index3", "right_middle3"]
    frames = [0, 3, 7, 11]
    first = 1 if kind == "bvh" else 0  # Blender's BVH import starts at frame 1, glTF's at time 0
    script = Path(__file__).with_name("blender_import.py")
    done = subprocess.run(
        [str(python), str(script), str(path), kind, "30", ",".join(names),
         ",".join(str(f + first) for f in frames)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    line = next((x for x in done.stdout.splitlines() if x.startswith("BLENDER ")), None)
    assert done.returncode == 0 and line, done.stdout[-2000:] + done.stderr[-2000:]
    report = json.loads(line.removeprefix("BLENDER "))
    assert report["bones"] == 55
    assert report["frame_range"] == [first, first + 11]
    fk = _fk(poses, trans, rest)
    for frame in frames:
        for name in names:
            x, y, z = report["positions"][str(frame + first)][name]
            expected = fk[frame, SMPLX_JOINT_NAMES.index(name)]
            np.testing.assert_allclose([x, z, -y], expected, atol=1e-3, err_msg=f"{name} {frame}")


def _validate_glb(path):
    """The Khronos validator's issues for ``path``, or a skip where it is not installed."""
    import json
    import os
    import shutil
    import subprocess
    from pathlib import Path

    modules = Path(os.environ.get("GLTF_VALIDATOR_DIR", Path(__file__).parents[1] / ".ci" / "node"))
    if shutil.which("node") is None or not (modules / "node_modules" / "gltf-validator").is_dir():
        pytest.skip(f"no node or no gltf-validator in {modules}")
    script = (
        "const v = require('gltf-validator'); const fs = require('fs');"
        "v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[1])))"
        ".then(r => console.log(JSON.stringify(r.issues)));"
    )
    done = subprocess.run(
        ["node", "-e", script, str(path)], cwd=modules, capture_output=True, text=True, timeout=300,
        env={**os.environ, "NODE_PATH": str(modules / "node_modules")},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_with_an_smplx_model_the_glb_holds_the_skinned_body_and_its_expression_targets(tmp_path):
    """``--smplx-model``: the mesh for the recording's betas, skinned to the model's own joints,
    the 100 expression directions as morph targets that the animation's weights drive with the
    recording's expressions; valid glTF. The model is a stand-in built by the face-vertex tests
    (SMPL-X's keys, shapes and conventions, random values)."""
    from globaldiff.cli.export import main
    from globaldiff.data.beat2 import save_beat2_motion

    from .metrics.test_face_vertices import write_standin_smplx

    model = write_standin_smplx(tmp_path / "models" / "smplx" / "SMPLX_NEUTRAL_2020.npz")
    poses, trans, _ = _motion()
    rng = np.random.default_rng(5)
    expressions = rng.standard_normal((12, 100)).astype(np.float32)
    betas = rng.standard_normal(300).astype(np.float32)
    save_beat2_motion(tmp_path / "in" / "2_scott_0_1_1.npz", poses, trans, expressions, betas)
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--format", "glb",
                 "--smplx-model", str(tmp_path / "models"), "--no-progress"]) == 0  # fmt: skip
    path = tmp_path / "out" / "2_scott_0_1_1.glb"
    with np.load(model) as data:
        shaped = data["v_template"] + data["shapedirs"][..., :300] @ betas.astype(np.float64)
        joints = data["J_regressor"] @ shaped
        directions = data["shapedirs"][..., 300:400]
    world, glb = _glb_positions(path)
    np.testing.assert_allclose(world[:, :55], _fk(poses, trans, joints), atol=1e-4)
    gltf, read = glb["gltf"], glb["read"]
    primitive = gltf.meshes[0].primitives[0]
    np.testing.assert_allclose(read(primitive.attributes.POSITION, 3), shaped, atol=1e-5)
    assert len(primitive.targets) == 100
    np.testing.assert_allclose(
        read(primitive.targets[7]["POSITION"], 3), directions[..., 7], atol=1e-6
    )
    (weights,) = [c for c in gltf.animations[0].channels if c.target.path == "weights"]
    sampler = gltf.animations[0].samplers[weights.sampler]
    np.testing.assert_allclose(read(sampler.output, 1).reshape(12, 100), expressions, atol=1e-6)
    issues = _validate_glb(path)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    with pytest.raises(SystemExit):  # an unknown option is argparse's
        main(["x", "--out", "y", "--smplx"])
    assert main([str(tmp_path / "in"), "--out", str(tmp_path / "o2"), "--smplx-model",
                 str(tmp_path / "nowhere")]) == 2  # fmt: skip


def test_posed_vertices_move_rigidly_with_the_joint_that_holds_them(tmp_path):
    """Linear blend skinning of the SMPL-X body: at the rest pose the shaped template; a vertex
    that one joint holds alone keeps its offset from that joint, rotated by its global rotation."""
    from globaldiff.export import SmplxMesh, posed_vertices
    from globaldiff.kinematics import axis_angle_to_matrix

    from .metrics.test_face_vertices import write_standin_smplx

    write_standin_smplx(tmp_path / "smplx" / "SMPLX_NEUTRAL_2020.npz")
    mesh = SmplxMesh.from_model(tmp_path, np.full(300, 0.5))
    poses, trans, _ = _motion(frames=3)
    rest = posed_vertices(mesh, np.zeros((1, 165)), np.zeros((1, 3)))
    np.testing.assert_allclose(rest[0], mesh.vertices, atol=1e-5)
    posed = posed_vertices(mesh, poses, trans)
    skeleton = Skeleton.smplx(torch.from_numpy(mesh.joints))
    rotations = axis_angle_to_matrix(torch.from_numpy(poses).double().reshape(3, 55, 3))
    global_rotations, joints = (x.numpy() for x in skeleton.forward_kinematics(
        rotations, torch.from_numpy(trans).double()
    ))  # fmt: skip
    held = np.flatnonzero(mesh.weights.max(axis=1) == 1.0)[::97]
    owner = mesh.weights[held].argmax(axis=1)
    expected = joints[:, owner] + np.einsum(
        "tvab,vb->tva", global_rotations[:, owner], mesh.vertices[held] - mesh.joints[owner]
    )
    np.testing.assert_allclose(posed[:, held], expected, atol=1e-4)


def test_the_3d_view_draws_a_shaded_mesh_where_one_is_given(tmp_path):
    from globaldiff.cli.render import main
    from globaldiff.data.beat2 import save_beat2_motion
    from globaldiff.export import SmplxMesh, posed_vertices
    from globaldiff.visualization import PerspectiveRenderer, motion_positions

    from .metrics.test_face_vertices import write_standin_smplx

    write_standin_smplx(tmp_path / "models" / "smplx" / "SMPLX_NEUTRAL_2020.npz")
    mesh = SmplxMesh.from_model(tmp_path / "models")
    poses, trans, _ = _motion(frames=2)
    positions = motion_positions(poses, trans, mesh.joints.astype(np.float32))
    vertices = posed_vertices(mesh, poses, trans)
    renderer = PerspectiveRenderer(
        {"bones": positions, "mesh": positions}, meshes={"mesh": (vertices, mesh.faces)}
    )
    frame = renderer.frame(0).astype(int)
    # the mesh panels (right half) hold far more coloured, shaded pixels than the bones' panels
    coloured = (frame.max(-1) - frame.min(-1)) > 30
    assert coloured[:, 640:].sum() > 2 * coloured[:, :640].sum() > 0
    shades = np.unique(frame[:, 640:][coloured[:, 640:]].sum(-1) // 16)
    assert len(shades) > 10  # shaded by the light, not one flat colour
    with pytest.raises(ValueError, match="meshes for \\['other'\\]"):
        PerspectiveRenderer({"a": positions}, meshes={"other": (vertices, mesh.faces)})
    save_beat2_motion(tmp_path / "m.npz", poses, trans)
    assert main([str(tmp_path / "m.npz"), "--out", str(tmp_path / "m.mp4"), "--smplx-model",
                 str(tmp_path / "models"), "--size", "640x360"]) == 0  # fmt: skip
    assert (tmp_path / "m.mp4").stat().st_size > 1000
