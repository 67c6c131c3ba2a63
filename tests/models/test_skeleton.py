"""Linear blend skinning in numpy: bind space round trips, posed palettes nest like glTF's node
transforms, and four influences blend as their weights say."""

import numpy as np
import pytest

from gazelink.models.geometry import Mesh, merge
from gazelink.models.skeleton import Skeleton, Skin, bind_space, blend, skin_points


def rot_z(deg, about=(0.0, 0.0, 0.0)):
    a = np.radians(deg)
    m = np.eye(4)
    m[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    c = np.asarray(about)
    m[:3, 3] = c - m[:3, :3] @ c
    return m


def translate(t):
    m = np.eye(4)
    m[:3, 3] = t
    return m


def chain():
    """root (0) -> upper (1, at x=1) -> lower (2, at x=2), and a sibling (3) of upper."""
    local = [translate((0.0, 0.0, 0.0)), translate((1.0, 0.0, 0.0)), translate((1.0, 0.0, 0.0)),
             translate((0.0, 1.0, 0.0))]
    parents = np.array([-1, 0, 1, 0])
    world = [local[0]]
    for i in range(1, 4):
        world.append(world[parents[i]] @ local[i])
    ibm = np.stack([np.linalg.inv(w) for w in world])
    return Skeleton(parents, np.stack(world), np.arange(4), ibm), local, parents


def world_of(local, parents, pose):
    """World matrices by walking the tree with each posed node's local transform followed by
    its pose: what a glTF viewer would compute."""
    out = []
    for i, m in enumerate(local):
        m = m @ pose.get(i, np.eye(4))
        out.append(m if parents[i] < 0 else out[parents[i]] @ m)
    return np.stack(out)


def test_rest_palette_of_bind_matrices_is_identity():
    sk, _, _ = chain()
    assert np.allclose(sk.rest_palette, np.eye(4))
    assert sk.posed_palette({}) is sk.rest_palette


def test_posed_palettes_nest_like_node_transforms():
    sk, local, parents = chain()
    pose = {1: rot_z(30), 2: rot_z(-50), 3: rot_z(10)}
    expected = world_of(local, parents, pose) @ sk.inverse_binds
    assert np.allclose(sk.posed_palette(pose), expected, atol=1e-12)
    only_upper = world_of(local, parents, {1: rot_z(30)}) @ sk.inverse_binds
    assert np.allclose(sk.posed_palette({1: rot_z(30)}), only_upper, atol=1e-12)
    assert np.allclose(sk.posed_palette({1: rot_z(30)})[[0, 3]], np.eye(4))  # not below it: at rest


def test_a_head_frame_change_as_a_local_one():
    sk, local, parents = chain()
    turn = rot_z(25, about=(2.0, 0.0, 0.0))  # about the lower joint's origin, in the head frame
    palette = sk.posed_palette({2: sk.local_delta(2, turn)})
    assert np.allclose(palette[2], turn @ sk.rest_palette[2], atol=1e-12)


def random_skin(rng, n, palette):
    joints = rng.integers(0, len(palette), (n, 4)).astype(np.int32)
    w = rng.random((n, 4)).astype(np.float32)
    return Skin(joints, w / w.sum(axis=1, keepdims=True), palette)


def random_palette(rng, count):
    """Joints up to ~40° apart and scaled a little (blends of them stay well conditioned)."""
    out = []
    for _ in range(count):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        a = rng.uniform(-0.7, 0.7)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        m = np.eye(4)
        m[:3, :3] = (np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k) * rng.uniform(0.8, 1.2)
        m[:3, 3] = rng.normal(size=3)
        out.append(m)
    return np.stack(out)


def test_bind_space_is_exact_where_a_vertexs_joints_disagree_at_rest():
    """Four influences whose rest matrices all differ (a file bound in another pose): bind
    space, skinned again by the rest palette, is the rest geometry; morphs stay linear."""
    rng = np.random.default_rng(3)
    n = 200
    palette = random_palette(rng, 7)
    skin = random_skin(rng, n, palette)
    pos, nrm = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    deltas = rng.normal(size=(3, n, 3)) * 0.01
    bind = bind_space(pos, nrm, deltas, deltas, skin)
    assert np.allclose(skin_points(bind.positions, skin, palette), pos, atol=1e-9)
    lin = blend(skin, palette)[:, :3, :3]
    assert np.allclose(np.einsum("nij,nj->ni", lin, bind.deltas[1]), deltas[1], atol=1e-12)
    # posed: each vertex is the weighted sum of its joints' posed matrices on its bind position
    posed = random_palette(rng, 7)
    expected = sum(skin.weights[:, k, None] * np.einsum("nij,nj->ni", posed[skin.joints[:, k], :3, :3],
                                                        bind.positions) + skin.weights[:, k, None]
                   * posed[skin.joints[:, k], :3, 3] for k in range(4))
    assert np.allclose(skin_points(bind.positions, skin, posed), expected, atol=1e-9)


def test_merged_skins_keep_one_palette_or_stack_theirs():
    rng = np.random.default_rng(1)
    shared = random_palette(rng, 3)
    tri = np.array([[0, 1, 2]])

    def part(palette):
        return Mesh.build(rng.normal(size=(3, 3)), np.ones((3, 3)), (1, 1, 1), tri,
                          skin=random_skin(rng, 3, palette))

    a, b = part(shared), part(shared)
    m = merge([a, b])
    assert m.skin.palette is shared and np.array_equal(m.skin.joints, np.vstack([a.skin.joints, b.skin.joints]))
    c = part(random_palette(rng, 2))
    m = merge([a, c])
    assert len(m.skin.palette) == 5 and np.array_equal(m.skin.joints[3:], c.skin.joints + 3)
    assert np.allclose(m.skin.palette[3:], c.skin.palette)
    with pytest.raises(ValueError, match="skinned and rigid"):
        merge([a, Mesh.build(np.zeros((3, 3)), np.ones((3, 3)), (1, 1, 1), tri)])
