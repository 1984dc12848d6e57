"""Robot motion: turn-rate bound, speed bound, walls and robots block, contacts recorded."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.messages import Command, RunRequest
from services.world_sim.robots import Bodies
from services.world_sim.world import World, heading_error


def cmd(robot: int, k: int, v: float, w: float, done: bool = False) -> Command:
    return Command(run="r", robot=robot, k=k, v_m_s=v, omega_rad_s=w, done=done)


def cycles_to_turn(
    world_params: dict[str, float | str], omega: float, angle_deg: float = 90.0
) -> int:
    w = World(
        RunRequest(
            run="r",
            field="M",
            method="bus",
            n_robots=1,
            seed=0,
            world={"spin_up_s": 0.0, **world_params},
        )
    )
    w.reset()
    assert w.truth is not None
    theta0 = w.truth.robots[0].theta
    for k in range(100):
        _, truth = w.step({0: cmd(0, k, 0.0, omega)})
        if abs(heading_error(truth.robots[0].theta, theta0)) >= math.radians(angle_deg) - 1e-9:
            return k + 1
    raise AssertionError("never turned")


def test_a_90_degree_turn_at_30_deg_per_s_takes_six_cycles() -> None:
    # design §3.3: rotate at a bounded rate; 90 deg / 30 deg/s = 3 s = 6 cycles of 0.5 s,
    # however hard the robot asks (the command is clipped).
    assert cycles_to_turn({}, omega=10.0) == 6
    assert cycles_to_turn({}, omega=-10.0) == 6
    assert cycles_to_turn({"turn_rate_deg_s": 15.0}, omega=10.0) == 12


def test_instant_turning_is_unbounded() -> None:
    omega = math.radians(90) / 0.5
    assert cycles_to_turn({"turn_rate_deg_s": "instant"}, omega=omega) == 1
    assert cycles_to_turn({"turn_rate_deg_s": 0}, omega=omega) == 1


def test_speed_is_clipped_to_v_max() -> None:
    b = Bodies(
        np.array([3 + 2.5j]),
        np.array([0.0]),
        radius_m=0.15,
        arena_m=(7, 5),
        v_max_m_s=0.15,
        turn_rate_rad_s=math.radians(30),
    )
    b.command(0, 1.0, 0.0)
    for _ in range(10):
        b.step(0.05)
    assert b.z[0] == complex(3 + 0.15 * 0.5, 2.5) or abs(b.z[0] - (3.075 + 2.5j)) < 1e-12


def test_two_robots_driven_at_each_other_touch_but_never_overlap() -> None:
    b = Bodies(
        np.array([2 + 2.5j, 3 + 2.5j]),
        np.array([0.0, math.pi]),
        radius_m=0.15,
        arena_m=(7, 5),
        v_max_m_s=0.15,
        turn_rate_rad_s=math.radians(30),
    )
    b.command(0, 0.15, 0.0)
    b.command(1, 0.15, 0.0)
    gaps = []
    for _ in range(200):
        b.step(0.05)
        gaps.append(abs(b.z[0] - b.z[1]) - 0.3)
    assert min(gaps) >= 0.0
    assert min(gaps) <= 2 * 0.15 * 0.05 + 1e-9  # they really met (blocked within one step)
    contacts = b.take_contacts()
    assert (0, 1) in contacts.pairs


def test_a_robot_driving_into_a_wall_stops_there_and_the_hit_is_recorded() -> None:
    w = World(
        RunRequest(run="r", field="M", method="bus", n_robots=1, seed=0, world={"spin_up_s": 0.0})
    )
    w.reset()
    hits = 0
    for k in range(60):  # heading +x from x = 6: the wall at 7 m is 0.85 m of travel away
        _, truth = w.step({0: cmd(0, k, 0.15, 0.0)} if k else {0: cmd(0, k, 0.0, 0.0)})
        if k == 0:
            w.bodies.theta[:] = 0.0
        hits += sum(1 for c in truth.collisions if c.a == 0 and c.b is None)
        assert truth.robots[0].x <= 7.0 - 0.15 + 1e-12
    assert hits > 0
    assert truth.robots[0].x == 7.0 - 0.15


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-0.3, 0.3), st.floats(-2.0, 2.0), st.floats(-math.pi, math.pi)),
        min_size=2,
        max_size=6,
    ),
    st.integers(0, 2**32 - 1),
)
def test_robots_never_overlap_and_never_leave_the_arena(
    moves: list[tuple[float, float, float]], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    n = len(moves)
    # Start on a lattice cluster so they meet soon.
    z0 = np.array([2.5 + 0.35 * (i % 3) + 1j * (2.0 + 0.35 * (i // 3)) for i in range(n)])
    b = Bodies(
        z0,
        np.array([m[2] for m in moves]),
        radius_m=0.15,
        arena_m=(7, 5),
        v_max_m_s=0.15,
        turn_rate_rad_s=math.radians(30),
    )
    for _cycle in range(40):
        for i, (v, w, _) in enumerate(moves):
            b.command(i, v * (1 + rng.random()), w * rng.random())
        for _ in range(10):
            b.step(0.05)
            d = np.abs(b.z[:, None] - b.z[None, :]) + np.eye(n) * 9
            assert d.min() >= 0.3 - 1e-12
            assert (b.z.real >= 0.15 - 1e-12).all()
            assert (b.z.real <= 6.85 + 1e-12).all()
            assert (b.z.imag >= 0.15 - 1e-12).all()
            assert (b.z.imag <= 4.85 + 1e-12).all()


def test_free_trajectory_matches_stepwise_integration() -> None:
    def make() -> Bodies:
        return Bodies(
            np.array([3 + 2j, 4 + 3j]),
            np.array([0.3, 2.0]),
            radius_m=0.15,
            arena_m=(7, 5),
            v_max_m_s=0.15,
            turn_rate_rad_s=math.radians(30),
        )

    a, b = make(), make()
    for x in (a, b):
        x.command(0, 0.1, 0.4)
        x.command(1, -0.12, -0.2)
    assert a.contact_free(0.5)
    traj = a.free_trajectory(0.05, 10)
    for j in range(10):
        b.step(0.05)
        assert np.allclose(traj[j], b.z, atol=1e-12)
    assert np.allclose(a.theta, b.theta)
    assert np.allclose(a.velocity, b.velocity)


@given(
    st.lists(
        st.tuples(
            st.floats(0.15, 6.85),
            st.floats(0.15, 4.85),
            st.floats(-0.3, 0.3),
        ),
        min_size=1,
        max_size=6,
    )
)
@settings(max_examples=300, deadline=None)
def test_contact_free_at_top_speed_holds_at_any_commanded_speed(
    robots: list[tuple[float, float, float]],
) -> None:
    # World.prepare checks before the commands come, at top speed; the step then skips its own
    # check. That is only right if the answer can only turn False as the speeds grow.
    b = Bodies(
        np.array([complex(x, y) for x, y, _ in robots]),
        np.zeros(len(robots)),
        radius_m=0.15,
        arena_m=(7, 5),
        v_max_m_s=0.3,
        turn_rate_rad_s=math.radians(30),
    )
    for i, (_, _, v) in enumerate(robots):
        b.command(i, v, 0.0)
    if b.contact_free(0.5, b.v_max_m_s):
        assert b.contact_free(0.5)


def test_instant_turn_happens_at_the_cycle_start_then_drives_straight() -> None:
    # With instant turning the whole cycle's turn comes first, so a 90 deg turn plus full speed
    # moves the disc v * cycle straight along the new heading (no arc).
    b = Bodies(
        np.array([3 + 2.5j]),
        np.array([0.0]),
        radius_m=0.15,
        arena_m=(7, 5),
        v_max_m_s=0.15,
        turn_rate_rad_s=math.inf,
        cycle_s=0.5,
    )
    b.command(0, 0.15, math.radians(90) / 0.5)
    for _ in range(10):
        b.step(0.05)
    assert abs(b.theta[0] - math.pi / 2) < 1e-12
    assert abs(b.z[0] - (3 + 2.575j)) < 1e-12


def _pair(z0: complex, z1: complex) -> Bodies:
    return Bodies(
        np.array([z0, z1]),
        np.array([0.0, 0.0]),
        radius_m=0.15,
        arena_m=(7, 5),
        v_max_m_s=0.15,
        turn_rate_rad_s=math.radians(30),
    )


def test_a_follower_keeps_up_with_a_slower_leader_moving_away() -> None:
    # Follower (0) at full speed right behind a leader (1) driving away at 0.05 m/s: contact
    # resolution must let the follower advance at the leader's speed, not freeze it.
    b = _pair(2.0 + 2.5j, 2.3 + 2.5j)
    b.command(0, 0.15, 0.0)
    b.command(1, 0.05, 0.0)
    for _ in range(200):  # 10 s
        b.step(0.05)
        assert abs(b.z[0] - b.z[1]) >= 0.3 - 1e-12
    assert abs(b.z[1] - (2.8 + 2.5j)) < 1e-9
    assert b.z[0].real > 2.8 - 0.3 - 0.01  # stayed in contact, moved 0.49 m of the leader's 0.5
    assert abs(b.velocity[0] - 0.05) < 1e-6
    assert (0, 1) in b.take_contacts().pairs


def test_a_glancing_contact_with_a_still_disc_slides_past() -> None:
    # Mover (0) aimed 0.2 m off the centre of a parked disc (1): it touches, slides along the
    # tangent and gets past instead of being blocked for good.
    b = _pair(2.0 + 2.3j, 3.0 + 2.5j)
    b.command(0, 0.15, 0.0)
    touched = False
    for _ in range(300):  # 15 s, 2.25 m of travel
        b.step(0.05)
        assert abs(b.z[0] - b.z[1]) >= 0.3 - 1e-12
        touched |= (0, 1) in b.take_contacts().pairs
    assert touched
    assert b.z[0].real > 3.5
    assert b.z[1] == 3.0 + 2.5j
