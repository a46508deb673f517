"""BatchWorld (the vector env's physics, no pymunk) against the pymunk World, the reference:
the same poses (to 1e-9 m; in practice bit for bit) and the same contact begin events, over
10,000 host periods of random commands that keep robots bumping into each other and into
walls, in every scenario; a copy reset on its own (an autoreset) stays equal too."""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env.batch_world import BatchWorld
from safetime_env.scenarios import list_scenarios, make_scenario
from safetime_env.world import World


@pytest.mark.slow
@pytest.mark.parametrize("name", list_scenarios())
def test_batch_world_equals_the_pymunk_world(name):
    n = {"corridor": 8, "testbed": 6, "arena": 20}[name]
    sc = make_scenario(name, n_robots=n)
    copies = 2
    radii = np.full(n, sc.radius)
    worlds = [World(sc.walls, radii, sc.wall_radius) for _ in range(copies)]
    batch = BatchWorld(sc.walls, radii, sc.wall_radius, copies)
    rng = np.random.default_rng(7)
    starts = np.stack([sc.initial_conditions(np.random.default_rng(k))[0] for k in range(copies)])
    for w, p in zip(worlds, starts):
        w.reset(p)
    batch.reset(starts)
    events = 0
    for step in range(10_000):
        if step % 2500 == 1250:  # copy 1 starts a new episode; copy 0 runs on
            fresh = sc.initial_conditions(np.random.default_rng(100 + step))[0]
            worlds[1].reset(fresh)
            batch.reset(fresh[None], copies=[1])
        held = rng.uniform(-1, 1, (1, copies, n, 2)) * [sc.v_max, sc.w_max]
        commands = np.repeat(held, sc.substeps, axis=0)
        # copy 1 (reset every 2,500 steps) is checked all along, copy 0 for 3,000 steps
        checked = range(copies) if step < 3000 else range(1, copies)
        out = {k: worlds[k].run(commands[:, k], sc.substep_dt) for k in checked}
        got = batch.run(commands, sc.substep_dt)
        for k, o in out.items():
            rr, rw = got.of_copy(k)
            assert np.array_equal(rr, o.robot_robot) and np.array_equal(rw, o.robot_wall), (step, k)
            events += len(rr) + len(rw)
            np.testing.assert_allclose(batch.poses[k], worlds[k].poses, rtol=0, atol=1e-9)
    assert events > 1000  # the comparison covered plenty of contacts


def test_batch_world_rejects_bad_input():
    walls = make_scenario("corridor").walls
    with pytest.raises(ValueError, match="n_copies"):
        BatchWorld(walls, [0.05], 0.0, 0)
    with pytest.raises(ValueError, match="radii"):
        BatchWorld(walls, [0.0], 0.0, 1)
    w = BatchWorld(walls, [0.05, 0.05], 0.0, 2)
    with pytest.raises(ValueError, match="poses"):
        w.reset(np.zeros((1, 2, 3)))
    w.reset(np.array([[[0.0, -0.75, 0.0], [0.5, -0.75, 0.0]]] * 2))
    with pytest.raises(ValueError, match="sub_commands"):
        w.run(np.zeros((5, 1, 2, 2)), 0.04)
    with pytest.raises(ValueError, match="h must"):
        w.run(np.zeros((5, 2, 2, 2)), 0.0)
