"""The organic town layout (curved streets, junctions at any angle) and house fronts with
recesses that the LiDAR enters."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lcpr_jax.data.synthetic import generate, plan_route
from lcpr_jax.data.synthetic import meshes as m
from lcpr_jax.data.synthetic.facades import add_recessed_house
from lcpr_jax.data.synthetic.layout import get_layout
from lcpr_jax.data.synthetic.organic import WIDTH, network
from lcpr_jax.data.synthetic.scene import build_world
from lcpr_jax.data.synthetic.sensors import RayScene
from lcpr_jax.errors import ConfigError

TINY = dict(azimuth_steps=256, image_size=(47, 155), progress=False, contact_sheet=False)


@pytest.fixture(scope="module")
def town():
    route = plan_route("urban-organic", 3, 120)
    return route, build_world("urban", 3, route, grid=True, layout="organic")


def test_streets_curve_vary_in_width_and_meet_at_any_angle():
    net = network(4)
    bows, scales, angles = [], [], []
    for points, scale in net.streets.values():
        chord = points[-1] - points[0]
        normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
        bows.append(np.abs((points - points[0]) @ normal).max())
        scales.append(scale)
    # Angles between the streets leaving each junction of the lattice's middle.
    ends = {}
    for points, _ in net.streets.values():
        for tip, nxt in ((points[0], points[1]), (points[-1], points[-2])):
            ends.setdefault(tuple(np.round(tip, 6)), []).append(np.arctan2(*(nxt - tip)[::-1]))
    for headings in ends.values():
        headings = np.sort(headings)
        if len(headings) >= 3:
            gaps = np.diff(np.r_[headings, headings[0] + 2 * np.pi])
            angles.extend(np.rad2deg(gaps))
    angles = np.array(angles)
    assert np.mean(np.array(bows) > 1.5) > 0.5  # most streets bow by over 1.5 m
    assert min(scales) < 0.9 and max(scales) > 1.2 and WIDTH[0] <= min(scales)
    assert np.mean(np.abs(angles - 90.0) > 15.0) > 0.3  # not a grid of right angles
    assert (angles < 60.0).any()  # diagonals make acute corners


def test_organic_town_has_revisits_and_nothing_on_the_road(town):
    route, world = town
    pos = route.positions
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    revisited = ((dist < 5.0) & np.triu(np.ones_like(dist, bool), k=30)).any(axis=0)
    assert revisited[route.pass_index == 1].mean() > 0.8
    street = get_layout("organic").street
    # Houses, balconies included, stand behind the curb of every street (in its width).
    house = np.isin(world.static.material, (m.FACADE, m.ROOF))
    corners = world.static.vertices[np.unique(world.static.triangles[house])]
    assert len(corners) > 1000
    assert world.roads.query(corners[:, :2].astype(np.float64))[0].min() > street.kerb
    # The rig stays in its lane: on the road of the street it drives, far from the houses.
    d_route = world.roads.query(pos)[0]
    assert d_route.max() < street.kerb - 1.0
    # Setts: the road falls 3 % from its crown to the gutter (2 % in the other layouts).
    assert route.terrain.camber == get_layout("organic").camber == 0.03
    probe = pos[::5] + np.random.default_rng(0).normal(0.0, 2.0, (len(pos[::5]), 2))
    d = world.roads.query(probe)[0]
    road = d < street.kerb - 0.3
    fall = world.ground_height(probe) - route.terrain.height(probe)
    assert road.sum() > 20
    np.testing.assert_allclose(fall[road], -0.03 * d[road], atol=1e-9)
    # Parked cars only on streets wide enough, slots at the street's own parking line.
    slots = world.parking
    assert slots.shape[1] == 7 and (slots[slots[:, 5] > 0, 6] >= 1.0).all()
    np.testing.assert_allclose(world.roads.query(slots[:, :2])[0], street.parking, atol=0.2)


def test_organic_same_arguments_same_bytes(tmp_path):
    for run in ("a", "b"):
        generate(tmp_path / run, "00", "urban-organic", 1, 1, **TINY)
    for kind in ("velodyne", "image_2"):
        files = [
            sorted((tmp_path / run / "sequences" / "00" / kind).iterdir()) for run in ("a", "b")
        ]
        assert [p.read_bytes() for p in files[0]] == [p.read_bytes() for p in files[1]]


def _front_depths(mesh, width=14.0, height=14.0):
    """Ranges [n] of horizontal rays shot square at a house front from 10 m out."""
    u = np.linspace(-width / 2 + 0.5, width / 2 - 0.5, 120)
    z = np.linspace(0.3, height - 0.5, 40)
    uu, zz = np.meshgrid(u, z)
    origins = np.stack([uu.ravel(), np.full(uu.size, -10.0), zz.ravel()], 1).astype(np.float32)
    t, tri, _ = RayScene([mesh]).cast(origins, np.array([0.0, 1.0, 0.0], np.float32))
    return t[tri >= 0]


def test_recessed_fronts_have_depth_the_laser_enters():
    # A house 14 m wide, 10 m deep, front face at y = 0 facing -y (the street).
    params = (3.0, 3.2, 0.0)
    flat, deep = m.MeshBuilder(), m.MeshBuilder()
    m.add_box(flat, (0.0, 5.0), (14.0, 10.0), 0.0, 14.0, 0.0, m.FACADE, (0.7, 0.6, 0.5), params)
    add_recessed_house(
        deep, (0.0, 5.0), 14.0, 10.0, 0.0, 14.0, (0.7, 0.6, 0.5), (0.3,) * 3, params, (0, -1)
    )
    flat_t, deep_t = _front_depths(flat.build()), _front_depths(deep.build())
    np.testing.assert_allclose(flat_t, 10.0, atol=1e-4)
    assert deep_t.min() < 9.6  # balconies or piers stand out...
    assert np.mean(deep_t > 10.25) > 0.4  # ...the window wall sits behind them
    assert deep_t.max() > 10.9  # a doorway or arcade goes deeper still
    assert np.percentile(deep_t, 90) - np.percentile(deep_t, 10) > 0.3


def test_recesses_camber_and_hills_are_options_for_other_layouts(tmp_path):
    generate(tmp_path / "flat", "00", "urban-loop", 2, 1, **TINY)
    generate(tmp_path / "deep", "00", "urban-loop", 2, 1, facade_recesses=True, **TINY)
    seq = [tmp_path / name / "sequences" / "00" for name in ("flat", "deep")]
    records = [json.loads((s / "synthetic.json").read_text()) for s in seq]
    assert "facade_recesses" not in records[0] and records[1]["facade_recesses"] is True
    scans = [np.fromfile(s / "velodyne" / "000000.bin", np.float32) for s in seq]
    assert scans[0].tobytes() != scans[1].tobytes()
    # Camber and hills are options too: recorded, and the rig rides the other ground.
    generate(tmp_path / "hilly", "00", "urban-loop", 2, 1, camber=0.03, hills=3.0, **TINY)
    record = json.loads((tmp_path / "hilly" / "sequences" / "00" / "synthetic.json").read_text())
    assert (record["camber"], record["hills"]) == (0.03, 3.0) and "camber" not in records[0]
    poses = [(tmp_path / n / "poses" / "00.txt").read_text() for n in ("flat", "hilly")]
    assert poses[0] != poses[1]
    with pytest.raises(ConfigError, match="camber 0.5"):
        generate(tmp_path / "bad", "00", "urban-loop", 2, 1, camber=0.5, **TINY)
    # The same town: recesses change the fronts, not where the houses stand.
    route = plan_route("urban-loop", 2, 60)
    layout = get_layout("residential")
    worlds = [
        build_world("urban", 2, route, grid=True, layout=dataclasses.replace(layout, recesses=r))
        for r in (False, True)
    ]
    roofs = [w.static.material == m.ROOF for w in worlds]
    fronts = [(w.static.material == m.FACADE).sum() for w in worlds]
    assert fronts[1] > 3 * fronts[0]
    top = [
        w.static.vertices[w.static.triangles[r].ravel(), 2].max()
        for w, r in zip(worlds, roofs, strict=True)
    ]
    assert top[0] == pytest.approx(top[1], abs=0.05)  # (the hills under other corners)
