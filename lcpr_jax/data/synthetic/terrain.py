"""Ground that is not flat: hills from the seed, and the street's cross profile (camber,
gutter, curb, raised sidewalk), applied to a world by moving its vertices up.

The town is built on flat ground and then every vertex is raised by the ground height at
its x, y (buildings and poles shear by the few-percent slope of the hills, which nobody
sees); vertices at the foot of an object go 0.5 m further down so no gap opens under it.
"""

from __future__ import annotations

import numpy as np

from lcpr_jax.data.synthetic import meshes as m

CAMBER = 0.02  # the road falls 2 % from its crown to the gutter
CURB_AT, CURB_HEIGHT, CURB_WIDTH = 5.5, 0.15, 0.3  # metres from the street centre (default)
SUSPENSION_DEG = 0.25  # per-frame pitch and roll of the car body (std, degrees)


class Terrain:
    """Smooth hills z(x, y) [m]: a few long waves (150-450 m) with random directions.

    `amplitude` 0 gives flat ground (waterways: the water must stay level).
    """

    def __init__(
        self,
        seed: int,
        amplitude: float = 2.2,
        waves: int = 4,
        kerb: float = CURB_AT,
        camber: float = CAMBER,
    ):
        self.seed = seed
        self.kerb = kerb  # the street's curb (layout.Street.kerb), metres from its centre
        self.camber = camber  # the road's fall from crown to gutter (layout.Layout.camber)
        rng = np.random.default_rng([seed, 808])
        angle = rng.uniform(0, 2 * np.pi, waves)
        k = 2 * np.pi / rng.uniform(150.0, 450.0, waves)
        self.k = np.stack([np.cos(angle), np.sin(angle)], 1) * k[:, None]  # [W, 2]
        self.phase = rng.uniform(0, 2 * np.pi, waves)
        self.amp = amplitude * rng.uniform(0.4, 1.0, waves) / np.sqrt(waves)

    def height(self, xy) -> np.ndarray:
        """Heights [n] at xy [n, 2]."""
        arg = np.asarray(xy, np.float64) @ self.k.T + self.phase
        return np.sin(arg) @ self.amp

    def gradient(self, xy) -> np.ndarray:
        """dz/dx, dz/dy [n, 2] at xy [n, 2]."""
        arg = np.asarray(xy, np.float64) @ self.k.T + self.phase
        return (np.cos(arg) * self.amp) @ self.k


def street_profile(d, kerb: float = CURB_AT, camber: float = CAMBER) -> np.ndarray:
    """Height [n] of the street's cross section at distance `d` [n] from its centre line:
    crown, `camber` (2 %) down to the gutter at `kerb`, a 15 cm curb, then the sidewalk."""
    d = np.asarray(d, np.float64)
    road = -camber * np.minimum(d, kerb)
    curb = CURB_HEIGHT * np.clip((d - kerb) / CURB_WIDTH + 0.5, 0.0, 1.0)
    return road + curb


def ground_height(world_kind: str, terrain: Terrain, roads, xy) -> np.ndarray:
    """Ground height [n] at xy [n, 2]: hills plus, in towns, the street profile."""
    z = terrain.height(xy)
    if world_kind == "urban" and roads is not None:
        d = roads.query(np.asarray(xy, np.float64))[0]
        z = z + street_profile(d, terrain.kerb, terrain.camber)
    return z


def raise_mesh(mesh: m.Mesh, heights) -> m.Mesh:
    """The mesh with every vertex moved up by `heights(xy [V, 2]) -> [V]`; object feet
    (vertices at z <= 0.01 not on the ground) go 0.5 m deeper."""
    if not mesh.num_triangles:
        return mesh
    v = mesh.vertices.astype(np.float64)
    dz = heights(v[:, :2])
    on_ground = np.zeros(len(v), bool)
    on_ground[mesh.triangles[mesh.material == m.GROUND].ravel()] = True
    dz = dz - 0.5 * ((v[:, 2] <= 0.01) & ~on_ground)
    out = v.copy()
    out[:, 2] += dz
    return m.Mesh(out.astype(np.float32), mesh.triangles, mesh.material, mesh.colour, mesh.params)


def ground_grid(lo, hi, cell: float):
    """A flat ground grid: vertices [V, 3] and triangles [F, 3] from lo to hi [2]."""
    gx = np.arange(lo[0], hi[0] + cell, cell)
    gy = np.arange(lo[1], hi[1] + cell, cell)
    xx, yy = np.meshgrid(gx, gy)
    vertices = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], 1)
    idx = np.arange(xx.size).reshape(len(gy), len(gx))
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1]
    d = d.ravel()
    return vertices, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def pose_tilt(terrain: Terrain, xy, yaw, lateral, rng) -> tuple[np.ndarray, np.ndarray]:
    """Pitch and roll [n] (radians) of a car at xy [n, 2] heading `yaw` [n], `lateral` [n]
    metres right of the street centre: the hills' slope, the camber, the suspension."""
    grad = terrain.gradient(xy)
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], 1)
    pitch = -np.arctan(np.einsum("nd,nd->n", grad, fwd))  # nose up on an uphill road
    # Camber: the road falls away from the crown, to the right when right of centre.
    camber = terrain.camber * np.sign(lateral) * (np.abs(lateral) < terrain.kerb)
    roll = np.arctan(np.einsum("nd,nd->n", grad, left) + camber)
    noise = np.deg2rad(SUSPENSION_DEG) * rng.standard_normal((2, len(yaw)))
    return pitch + noise[0], roll + noise[1]
