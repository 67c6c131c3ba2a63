"""A brought avatar's skeleton and linear blend skinning, in numpy (the renderer's vertex shader
does the same arithmetic on the GPU).

Every vertex of a brought avatar is skinned: up to four joints of one *palette* with weights
summing to 1. A palette entry is a node of the file with an inverse bind matrix: a joint of a
glTF skin (its own inverse bind matrix), or the node a plain mesh hangs under (identity), so a
mesh under an eye bone follows the bone like a skinned one. Its skinning matrix is the node's
world matrix in the head frame times its inverse bind matrix; the mesh's own rest geometry is
kept in the head frame (what checks and the contact sheet read), and `bind_space` takes it back
into the space the skinning matrices act on, exactly, vertex by vertex.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

INFLUENCES = 4


@dataclass(frozen=True, eq=False)
class Skin:
    """How a mesh's vertices follow the palette: `joints` (n, 4) palette indices and `weights`
    (n, 4) (rows sum to 1); `palette` (E, 4, 4) the rest skinning matrices, bind space -> head
    frame."""

    joints: np.ndarray
    weights: np.ndarray
    palette: np.ndarray


def blend(skin: Skin, palette: np.ndarray) -> np.ndarray:
    """(n, 4, 4): each vertex's weighted sum of its joints' matrices from `palette` (the
    weights summed to 1 in float64, so the blend stays affine)."""
    w = skin.weights.astype(np.float64)
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    return np.einsum("nk,nkij->nij", w, palette[skin.joints])


@dataclass(frozen=True)
class BindSpace:
    """A skinned mesh's geometry where its skinning matrices act on it."""

    positions: np.ndarray  # (n, 3)
    normals: np.ndarray  # (n, 3)
    deltas: np.ndarray  # (k, n, 3) morph slots
    normal_deltas: np.ndarray  # (k, n, 3)


def bind_space(positions: np.ndarray, normals: np.ndarray, deltas: np.ndarray, normal_deltas: np.ndarray,
               skin: Skin) -> BindSpace:
    """Head-frame rest geometry back into bind space: each vertex through the inverse of its
    blended rest matrix (morph deltas and normals through its linear part, as the shader
    applies it to them), so that skinning with the rest palette gives the rest geometry back."""
    m = blend(skin, skin.palette)
    det = np.linalg.det(m)
    inv = np.empty_like(m)
    ok = np.abs(det) > 1e-18
    inv[ok] = np.linalg.inv(m[ok])
    inv[~ok] = np.linalg.pinv(m[~ok]) if np.any(~ok) else inv[~ok]  # a blend that collapses a vertex
    lin = inv[:, :3, :3]
    p = np.einsum("nij,nj->ni", lin, positions) + inv[:, :3, 3]
    n = np.einsum("nij,nj->ni", lin, normals)
    d = np.einsum("nij,knj->kni", lin, deltas)
    nd = np.einsum("nij,knj->kni", lin, normal_deltas)
    return BindSpace(p, n, d, nd)


def skin_points(points: np.ndarray, skin: Skin, palette: np.ndarray) -> np.ndarray:
    """Bind-space points (n, 3) through their blended matrices from `palette`."""
    m = blend(skin, palette)
    return np.einsum("nij,nj->ni", m[:, :3, :3], points) + m[:, :3, 3]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """The file's node tree in the head frame, and the palette its meshes are skinned to."""

    parents: np.ndarray  # (N,) int, -1 at a root
    rest_world: np.ndarray  # (N, 4, 4) each node's rest world matrix, head frame
    palette_nodes: np.ndarray  # (E,) the node each palette entry follows
    inverse_binds: np.ndarray  # (E, 4, 4)
    names: tuple[str, ...] = ()

    @functools.cached_property
    def rest_palette(self) -> np.ndarray:
        return np.einsum("eij,ejk->eik", self.rest_world[self.palette_nodes], self.inverse_binds)

    @functools.cached_property
    def _depth(self) -> np.ndarray:
        depth = np.zeros(len(self.parents), int)
        for i in range(len(self.parents)):
            j = i
            while self.parents[j] >= 0:
                j = self.parents[j]
                depth[i] += 1
        return depth

    @functools.cached_property
    def _owner_cache(self) -> dict[frozenset[int], np.ndarray]:
        return {}

    def _owners(self, posed: frozenset[int]) -> np.ndarray:
        """(E,) for each palette entry the nearest posed node at or above it (-1: none); the
        same few nodes are posed every frame, so it is worked out once per set."""
        if posed in self._owner_cache:
            return self._owner_cache[posed]
        out = np.full(len(self.palette_nodes), -1)
        for e, node in enumerate(self.palette_nodes):
            j = int(node)
            while j >= 0 and j not in posed:
                j = int(self.parents[j])
            out[e] = j
        self._owner_cache[posed] = out
        return out

    def local_delta(self, node: int, head_delta: np.ndarray) -> np.ndarray:
        """The change of `node`'s local transform that moves it (and all below it) by
        `head_delta`, a 4x4 in the head frame, when no node above it is posed."""
        w = self.rest_world[node]
        return np.linalg.inv(w) @ head_delta @ w

    def posed_palette(self, pose: Mapping[int, np.ndarray]) -> np.ndarray:
        """(E, 4, 4) the skinning matrices with the nodes in `pose` posed: each one's local
        transform followed by its 4x4 (glTF's local order: rest, then the pose), everything
        below it following it; poses nest."""
        if not pose:
            return self.rest_palette
        moved: dict[int, np.ndarray] = {}
        for node in sorted(pose, key=lambda n: self._depth[n]):
            j = int(self.parents[node])
            while j >= 0 and j not in moved:
                j = int(self.parents[j])
            above = moved[j] if j >= 0 else np.eye(4)
            w = self.rest_world[node]
            moved[node] = above @ w @ pose[node] @ np.linalg.inv(w)
        owners = self._owners(frozenset(pose))
        out = self.rest_palette.copy()
        for node, delta in moved.items():
            sel = owners == node
            out[sel] = np.einsum("ij,ejk->eik", delta, out[sel])
        return out

    def node_named(self, name: str) -> int | None:
        return self.names.index(name) if name in self.names else None
