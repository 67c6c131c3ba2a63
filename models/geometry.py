"""Triangle meshes as plain numpy arrays, and the primitives the avatar and room are built of."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gazelink.models.skeleton import Skin

Color = tuple[float, float, float]


#: Morph-target slots: the left and the right eye's lid.
MORPH_SLOTS = 2


@dataclass(frozen=True)
class Surface:
    """A run of a mesh's triangles drawn with one material (a brought avatar's glTF material)."""

    first: int  # first triangle
    count: int  # triangles
    image: np.ndarray | None = None  # base-colour texture, (h, w, 4) uint8 RGBA, top row first
    alpha: float = 1.0  # base colour factor's alpha
    alpha_mode: str = "OPAQUE"  # OPAQUE, MASK or BLEND
    alpha_cutoff: float = 0.5
    shading: str = "lit"  # lit, toon (MToon, approximated) or unlit
    shade_color: Color = (0.6, 0.6, 0.6)  # toon: the base colour's multiplier in shadow
    shade_shift: float = 0.0  # toon: where the ramp sits on n·l (-1..1)
    toony: float = 0.9  # toon: 1 a hard edge, 0 a soft one
    double_sided: bool = False

    def moved(self, by: int) -> Surface:
        return Surface(self.first + by, self.count, self.image, self.alpha, self.alpha_mode, self.alpha_cutoff,
                       self.shading, self.shade_color, self.shade_shift, self.toony, self.double_sided)


@dataclass(frozen=True)
class Mesh:
    """Indexed triangles with up to two morph targets (slot 0: left lid, slot 1: right lid).

    Vertex i at weights (w0, w1) is `positions[i] + w0·deltas[0, i] + w1·deltas[1, i]`. For the
    lids, `positions` is the closed keyframe I and `deltas[k]` the difference W (open − closed),
    so each eye's lid is the paper's V = w·W + I with w = (m/n)·D.
    """

    positions: np.ndarray  # (n, 3) float32
    normals: np.ndarray  # (n, 3) float32
    colors: np.ndarray  # (n, 3) float32, linear 0..1
    indices: np.ndarray  # (m, 3) uint32
    deltas: np.ndarray  # (k, n, 3) float32, k >= 2 (slots past the lids: see models.vrm)
    normal_deltas: np.ndarray  # (k, n, 3) float32
    #: (n, 2) how much each vertex follows the left / right eye's joint (a skinned or attached
    #: eye; None: the mesh has no eye parts).
    eye_weights: np.ndarray | None = None
    uvs: np.ndarray | None = None  # (n, 2) base-colour texture coordinates
    surfaces: tuple[Surface, ...] = ()  # materials by triangle run (none: one plain surface)
    #: Linear blend skinning of every vertex (a brought avatar; None: rigid). The arrays above
    #: stay the rest pose in the mesh's frame; see models.skeleton.
    skin: Skin | None = None

    @staticmethod
    def build(positions: np.ndarray, normals: np.ndarray, colors: np.ndarray | Color,
              indices: np.ndarray, deltas: np.ndarray | None = None,
              normal_deltas: np.ndarray | None = None, slot: int = 0,
              eye_weights: np.ndarray | None = None, uvs: np.ndarray | None = None,
              surfaces: tuple[Surface, ...] = (), skin: Skin | None = None) -> Mesh:
        """`deltas` is (k, n, 3), or (n, 3) for a single target placed in `slot`."""
        p = np.asarray(positions, np.float32).reshape(-1, 3)
        c = np.broadcast_to(np.asarray(colors, np.float32), p.shape).copy()

        def slots(d: np.ndarray | None) -> np.ndarray:
            out = np.zeros((MORPH_SLOTS, *p.shape), np.float32)
            if d is None:
                return out
            d = np.asarray(d, np.float32)
            if d.ndim == 3:
                return d.reshape(d.shape[0], -1, 3).copy()
            out[slot] = d.reshape(-1, 3)
            return out

        ew = None if eye_weights is None else np.asarray(eye_weights, np.float32).reshape(-1, 2).copy()
        uv = None if uvs is None else np.asarray(uvs, np.float32).reshape(-1, 2).copy()
        return Mesh(p, np.asarray(normals, np.float32).reshape(-1, 3), c,
                    np.asarray(indices, np.uint32).reshape(-1, 3), slots(deltas), slots(normal_deltas), ew, uv,
                    tuple(surfaces), skin)

    def transformed(self, matrix: np.ndarray) -> Mesh:
        """The mesh with a 4x4 affine transform applied (normals by the inverse transpose); rigid
        (a skin's matrices belong to the frame it was made in, so it is dropped)."""
        m = np.asarray(matrix, np.float64)
        lin = m[:3, :3]
        nmat = np.linalg.inv(lin).T
        pos = self.positions @ lin.T + m[:3, 3]
        nrm = self.normals @ nmat.T
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
        return Mesh.build(pos, nrm, self.colors, self.indices, self.deltas @ lin.T,
                          self.normal_deltas @ nmat.T, eye_weights=self.eye_weights, uvs=self.uvs,
                          surfaces=self.surfaces)

    def with_color(self, color: Color) -> Mesh:
        return Mesh.build(self.positions, self.normals, color, self.indices, self.deltas, self.normal_deltas,
                          eye_weights=self.eye_weights, uvs=self.uvs, surfaces=self.surfaces, skin=self.skin)

    def has_morph(self, slot: int) -> bool:
        return bool(np.any(self.deltas[slot]))


def _padded(d: np.ndarray, k: int) -> np.ndarray:
    return d if len(d) == k else np.concatenate([d, np.zeros((k - len(d), *d.shape[1:]), d.dtype)])


def merge(meshes: list[Mesh]) -> Mesh:
    """One mesh of several; morph slots padded to the most any part has."""
    offset = 0
    idx = []
    for m in meshes:
        idx.append(m.indices + offset)
        offset += len(m.positions)
    k = max(len(m.deltas) for m in meshes)
    eyes = None
    if any(m.eye_weights is not None for m in meshes):
        eyes = np.concatenate([m.eye_weights if m.eye_weights is not None else np.zeros((len(m.positions), 2))
                               for m in meshes])
    uvs = None
    if any(m.uvs is not None for m in meshes):
        uvs = np.concatenate([m.uvs if m.uvs is not None else np.zeros((len(m.positions), 2)) for m in meshes])
    surfaces: list[Surface] = []
    tri = 0
    if any(m.surfaces for m in meshes):
        for m in meshes:
            surfaces += [s.moved(tri) for s in m.surfaces] or [Surface(tri, len(m.indices))]
            tri += len(m.indices)
    return Mesh.build(
        np.concatenate([m.positions for m in meshes]),
        np.concatenate([m.normals for m in meshes]),
        np.concatenate([m.colors for m in meshes]),
        np.concatenate(idx),
        np.concatenate([_padded(m.deltas, k) for m in meshes], axis=1),
        np.concatenate([_padded(m.normal_deltas, k) for m in meshes], axis=1),
        eye_weights=eyes, uvs=uvs, surfaces=tuple(surfaces), skin=_merged_skin(meshes),
    )


def _merged_skin(meshes: list[Mesh]) -> Skin | None:
    """The parts' skins as one: on one palette when they share it (the parts of one file),
    else their palettes one after another."""
    skins = [m.skin for m in meshes]
    if all(s is None for s in skins):
        return None
    if any(s is None for s in skins):
        raise ValueError("cannot merge skinned and rigid meshes (give the rigid ones a palette entry)")
    first = skins[0]
    assert first is not None
    palettes: list[np.ndarray] = []
    joints: list[np.ndarray] = []
    offset = 0
    for s in skins:
        assert s is not None
        shared = s.palette is first.palette
        joints.append(s.joints + (0 if shared else offset))
        if not shared or not palettes:
            palettes.append(s.palette)
            offset += len(s.palette)
    return Skin(np.concatenate(joints), np.concatenate([s.weights for s in skins if s is not None]),
                palettes[0] if len(palettes) == 1 else np.concatenate(palettes))


def smooth_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Vertex normals: the area-weighted sum of the normals of the triangles around each vertex."""
    tri = np.asarray(indices).reshape(-1, 3)
    p = np.asarray(positions, np.float64)
    fn = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    out = np.zeros_like(p)
    for k in range(3):
        np.add.at(out, tri[:, k], fn)
    return out / (np.linalg.norm(out, axis=1, keepdims=True) + 1e-12)


def grid_indices(rows: int, cols: int) -> np.ndarray:
    """Two triangles per cell of a (rows+1) x (cols+1) vertex grid, counter-clockwise."""
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    a = (r * (cols + 1) + c).ravel()
    b = a + 1
    d = a + cols + 1
    e = d + 1
    return np.stack([np.stack([a, d, b], 1), np.stack([b, d, e], 1)], 1).reshape(-1, 3)


def uv_sphere(radius: float = 1.0, rows: int = 24, cols: int = 32, color: Color = (1, 1, 1)) -> Mesh:
    """A sphere around the origin whose poles are on ±y; +z is 'forward'."""
    theta = np.linspace(np.pi / 2, -np.pi / 2, rows + 1)[:, None]  # elevation, top first
    phi = np.linspace(-np.pi, np.pi, cols + 1)[None, :]
    n = np.stack(np.broadcast_arrays(np.cos(theta) * np.sin(phi), np.sin(theta) + 0 * phi,
                                     np.cos(theta) * np.cos(phi)), -1).reshape(-1, 3)
    return Mesh.build(n * radius, n, color, grid_indices(rows, cols))


def ellipsoid(centre: tuple[float, float, float], radii: tuple[float, float, float],
              color: Color, rows: int = 24, cols: int = 32) -> Mesh:
    m = np.diag([*radii, 1.0])
    m[:3, 3] = centre
    return uv_sphere(1.0, rows, cols, color).transformed(m)


def box(centre: tuple[float, float, float], size: tuple[float, float, float], color: Color) -> Mesh:
    """An axis-aligned box with flat-shaded faces."""
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            corners = np.array([n + s * u + t * v for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
            faces.append(Mesh.build(corners * 0.5 * np.asarray(size) + centre, np.tile(n, (4, 1)),
                                    color, np.array([[0, 1, 2], [0, 2, 3]])))
    return merge(faces)
