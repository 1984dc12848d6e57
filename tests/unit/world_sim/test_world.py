"""The World core API (docs/contracts.md): reset, step, drop, end; determinism by seed."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.base import Message
from protocol.messages import Command, RunRequest
from services.misuse import Misuse
from services.world_sim.world import World


def req(**kw: object) -> RunRequest:
    base = {
        "run": "w1",
        "field": "M",
        "method": "cvtf",
        "n_robots": 4,
        "seed": 7,
        "world": {"spin_up_s": 20.0},
    }
    base.update(kw)
    return RunRequest.model_validate(base)


def cmds(world: World, k: int, v: float = 0.1, w: float = 0.2) -> dict[int, Command]:
    return {
        r: Command(run=world.request.run, robot=r, k=k, v_m_s=v, omega_rad_s=w * (r - 1.5))
        for r in world.awaiting
    }


def play(request: RunRequest, cycles: int = 30) -> list[dict[str, object]]:
    w = World(request)
    out = [o.model_dump() for o in w.reset()]
    for k in range(cycles):
        obs, truth = w.step(cmds(w, k))
        out += [o.model_dump() for o in obs] + [truth.model_dump()]
    return out


def test_same_seed_same_run_different_seed_different_run() -> None:
    for field in "MSN":
        a = play(req(field=field))
        assert a == play(req(field=field))
        assert a != play(req(field=field, seed=8))


def test_started_reset_and_step_follow_the_contract() -> None:
    w = World(req(), sim_id="simA")
    s = w.started
    assert s.run == "w1"
    assert s.sim == "simA"
    assert s.cycle_s == 0.5
    assert s.vt_db == "w1"
    assert (s.source.x, s.source.y) == (1.0, 2.5)
    assert [r.robot for r in s.robots] == [0, 1, 2, 3]
    obs = w.reset()
    assert [o.k for o in obs] == [0] * 4
    assert [o.robot for o in obs] == [0, 1, 2, 3]
    assert w.truth is not None
    assert w.truth.k == 0
    assert w.truth.n_puffs > 50
    for o in obs:
        assert 0 <= o.gas <= 1023
    # The fan blows along +x past the robots (off its sweeping jet only the weak room flow).
    assert sum(o.wind_rel_u for o in obs) > 0
    obs, truth = w.step(cmds(w, 0))
    assert [o.k for o in obs] == [1] * 4
    assert truth.k == 1
    assert truth.t_s == 0.5
    assert World(req(method="vtf")).started.vt_db is None


def test_camera_sees_the_others_and_misses_some_frames() -> None:
    w = World(req(world={"spin_up_s": 0.0, "cam_miss_prob": 0.3}))
    obs = w.reset()
    missing = 0
    for k in range(40):
        for o in obs:
            assert o.robot not in [q.robot for q in o.others]
            missing += o.own is None
            assert len(o.others) <= 3
        obs, _ = w.step(cmds(w, k, v=0.0, w=0.0))
    assert 0.15 < missing / (40 * 4) < 0.45


def test_a_missing_command_keeps_the_previous_one() -> None:
    w = World(req(n_robots=1, world={"spin_up_s": 0.0}))
    w.reset()
    _, truth = w.step({0: Command(run="w1", robot=0, k=0, v_m_s=0.1, omega_rad_s=0.0)})
    x1 = truth.robots[0].x
    _, truth = w.step({})
    assert truth.robots[0].x == pytest.approx(x1 - 0.05)  # heading pi, 0.1 m/s for 0.5 s


def test_run_ends_when_every_live_robot_is_done_and_drops_are_recorded() -> None:
    w = World(req())
    w.reset()
    dropped = w.drop(3, "liveliness token vanished")
    assert dropped.robot == 3
    assert dropped.k == 0
    done = {
        r: Command(run="w1", robot=r, k=0, v_m_s=0.0, omega_rad_s=0.0, done=r == 0)
        for r in w.awaiting
    }
    obs, truth = w.step(done)
    assert [o.robot for o in obs] == [1, 2]  # parked robot 0 gets no more observations
    assert [t.robot for t in truth.robots] == [0, 1, 2]
    assert truth.robots[0].home
    assert w.ended is None
    w.step(
        {
            r: Command(run="w1", robot=r, k=1, v_m_s=0.0, omega_rad_s=0.0, done=True)
            for r in w.awaiting
        }
    )
    assert w.ended is not None
    assert w.ended.reason == "all_home"
    assert w.ended.dropped == [3]
    with pytest.raises(RuntimeError, match="ended"):
        w.step({})
    with pytest.raises(ValueError, match="not live"):
        w.drop(3, "again")


def test_time_limit_and_losing_every_robot_end_the_run() -> None:
    w = World(req(time_limit_s=2.0, world={"spin_up_s": 0.0}))
    w.reset()
    for k in range(4):
        assert w.ended is None
        w.step(cmds(w, k))
    assert w.ended is not None
    assert w.ended.reason == "timeout"
    assert w.ended.k == 4
    w2 = World(req(n_robots=2))
    w2.reset()
    w2.drop(0, "x")
    w2.drop(1, "y")
    assert w2.ended is not None
    assert w2.ended.reason == "no_robots"


def test_commands_for_unknown_robots_are_refused() -> None:
    w = World(req(world={"spin_up_s": 0.0}))
    w.reset()
    with pytest.raises(ValueError, match="not live"):
        w.step({9: Command(run="w1", robot=9, k=0, v_m_s=0.0, omega_rad_s=0.0)})


def test_plume_reaches_the_start_points_hundreds_near_the_source_tens_far() -> None:
    # Calibration the robot agent relies on: near the source the sensor reads hundreds of
    # counts, at the start points (5 m downwind) tens above the baseline, and it varies.
    w = World(req(n_robots=1, world={"spin_up_s": 60.0}))
    w.reset()
    near = w.plume.concentration(np.array([1.5 + 2.5j]))
    far_reads = []
    for k in range(240):
        obs, _ = w.step(cmds(w, k, v=0.0, w=0.0))
        far_reads.append(obs[0].gas)
        near = np.append(near, w.plume.concentration(np.array([1.5 + 2.5j])))
    p = w.params
    assert p.adc_gain_counts_per_ppm * near.mean() > 100
    far = np.array(far_reads) - p.adc_baseline_counts
    assert 5 < far.max() < 200
    assert far.std() > 2


@pytest.mark.parametrize("field", ["M", "S", "N"])
def test_every_message_of_a_crowded_run_is_valid_on_the_wire(field: str) -> None:
    # The world builds its messages without validation (speed); here every one of them goes
    # through the codec and must come back equal, collisions and camera misses included.
    from protocol.codec import decode, encode

    w = World(req(field=field, n_robots=16, world={"spin_up_s": 10.0, "cam_miss_prob": 0.2}))
    messages: list[Message] = [w.started, *w.reset()]
    collisions = 0
    for k in range(60):
        obs, truth = w.step(cmds(w, k, v=0.15, w=0.05))
        messages += [*obs, truth]
        collisions += len(truth.collisions)
    assert collisions > 0
    for m in messages:
        assert decode(encode(m), [type(m)]) == m


@pytest.mark.parametrize("field", ["M", "S", "N"])
def test_the_bus_bytes_built_without_models_are_the_models_bytes(field: str) -> None:
    # The world service encodes its observation batches and truth frames straight from the
    # cycle's values (protocol/fast.py's wire Structs); every cycle of a crowd that collides,
    # with camera misses, a robot parked and one dropped, must give the bytes of the models.
    from protocol.codec import encode

    w = World(req(field=field, n_robots=16, world={"spin_up_s": 10.0, "cam_miss_prob": 0.2}))
    sensed = w.reset_sensed()
    collisions = 0
    for k in range(50):
        for robots in (None, set(sensed.robots[::2])):
            assert sensed.batch_bytes(robots) == encode(sensed.batch(robots))
        truth = w.truth
        assert truth is not None
        wire = w.truth_bytes()
        w._truth = None  # the frame not yet built: its bytes come from the values
        assert wire == w.truth_bytes() == encode(truth)
        collisions += len(truth.collisions)
        if k == 20:
            w.drop(3, "token vanished")
        commands = cmds(w, k, v=0.15, w=0.05)
        if k == 30:
            commands[5] = commands[5].model_copy(update={"done": True})
        sensed = w.step_observed(commands)
    assert collisions > 0
    assert 5 not in sensed.robots
    assert 3 not in sensed.ids


def test_driving_the_world_out_of_order_is_misuse() -> None:
    w = World(req(n_robots=1, world={"spin_up_s": 0.0}))
    with pytest.raises(Misuse, match=r"step\(\) before reset"):
        w.step({})
    w.reset()
    with pytest.raises(Misuse, match="called twice"):
        w.reset()
    w.step(cmds(w, 0))
    w.abort("operator stop")
    with pytest.raises(Misuse, match="which has ended"):
        w.step(cmds(w, 1))


@pytest.mark.parametrize("field", ["M", "S", "N"])
def test_air_moved_before_the_commands_gives_the_same_run(field: str) -> None:
    # The world service moves a cycle's air while the robots think (World.prepare); a crowd
    # that collides (the stepwise path) and a drop in between must not change a single value.
    def run(prepare: bool) -> list[dict[str, object]]:
        w = World(req(field=field, n_robots=16, world={"spin_up_s": 10.0}))
        out = [o.model_dump() for o in w.reset()]
        collisions = ahead = 0
        for k in range(40):
            if prepare:
                w.prepare()
                w.prepare()  # idempotent: one cycle's air, however often asked
                ahead += w._free_ahead  # contact-free at top speed: the step skips its check
            if k == 20:
                out.append(w.drop(3, "token vanished").model_dump())
            obs, truth = w.step(cmds(w, k, v=0.15, w=0.05))
            out += [o.model_dump() for o in obs] + [truth.model_dump()]
            collisions += len(truth.collisions)
        assert collisions > 0
        assert not prepare or 0 < ahead < 40  # both ways of the step's contact check taken
        return out

    assert run(prepare=True) == run(prepare=False)


def test_prepare_before_reset_or_after_the_end_moves_nothing() -> None:
    w = World(req(n_robots=1, world={"spin_up_s": 0.0}))
    w.prepare()  # before the spin-up: nothing to move yet
    reference = World(req(n_robots=1, world={"spin_up_s": 0.0}))
    assert [o.model_dump() for o in w.reset()] == [o.model_dump() for o in reference.reset()]
    w.abort("operator stop")
    n = w.wind.n
    w.prepare()
    assert w.wind.n == n
