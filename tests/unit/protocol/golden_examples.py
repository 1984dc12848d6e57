"""One fixed example per message kind; its encoding is committed under ``tests/golden/<kind>.msgpack``.

Values are deliberately not the defaults, so a changed default or field order shows up as a
changed golden file. A new kind needs an entry here and ``pytest --regen-golden`` once.
"""

from __future__ import annotations

from protocol import (
    AbortRun,
    BehaviourEvent,
    Collision,
    Command,
    CommandBatch,
    ErrorCode,
    ErrorReply,
    Message,
    Observation,
    ObservationBatch,
    Point,
    RobotDropped,
    RobotFinished,
    RobotPose,
    RobotReading,
    RobotSetup,
    RobotTruth,
    RunAccepted,
    RunEnded,
    RunRequest,
    RunStarted,
    TrackOutRecord,
    TruthBatch,
    TruthFrame,
    encode,
)
from protocol.scene import PlumeFrame
from protocol.vt import (
    VtAck,
    VtAcks,
    VtDigest,
    VtDump,
    VtInsert,
    VtInsertRec,
    VtItem,
    VtNear,
    VtNearReply,
    VtOp,
    VtPartial,
    VtSlotRec,
    VtState,
    VtStats,
    VtWrite,
    VtWriteBatch,
    VtWriteId,
)

_REQUEST = RunRequest(
    run="run-7",
    field="S",
    method="cvtf",
    n_robots=3,
    seed=12345,
    clock="realtime",
    time_limit_s=300.0,
    params={"lambda_": 8, "alpha": 0.25, "greedy": True, "note": "golden"},
    world={"wind_speed_m_s": 0.4},
)
_READING = RobotReading(robot=1, gas=812.0, wind_rel_u=-0.35, wind_rel_v=0.05)
_POSE = RobotPose(robot=2, x=1.25, y=3.5, theta=-1.5707963267948966)


def examples() -> dict[str, Message]:
    """kind -> example message."""
    items: list[Message] = [
        _POSE,
        _REQUEST,
        RunAccepted(run="run-7", sim="sim0"),
        RobotSetup(robot=1, start=Point(x=0.5, y=0.5), end=Point(x=6.5, y=4.5)),
        RunStarted(
            run="run-7",
            sim="sim0",
            request=_REQUEST,
            source=Point(x=1.0, y=2.5),
            robots=[
                RobotSetup(robot=0, start=Point(x=6.0, y=1.0), end=Point(x=6.5, y=0.5)),
                RobotSetup(robot=1, start=Point(x=6.0, y=2.0), end=Point(x=6.5, y=1.5)),
            ],
            cycle_s=0.5,
            vt_db="run-7-shared",
        ),
        AbortRun(run="run-7", reason="operator stop"),
        RunEnded(
            run="run-7", k=420, t_s=210.0, reason="timeout", detail="2 robots not home", dropped=[3]
        ),
        # An ErrorCode member: the golden bytes prove the enum encodes as its string.
        ErrorReply(code=ErrorCode.UNKNOWN_RUN, message="no run named run-9 is active on sim0"),
        Observation(
            run="run-7",
            robot=1,
            k=17,
            t_s=8.5,
            gas=812.0,
            wind_rel_u=-0.35,
            wind_rel_v=0.05,
            own=RobotPose(robot=1, x=4.0, y=2.0, theta=3.0),
            others=[_POSE],
        ),
        Command(run="run-7", robot=1, k=17, v_m_s=0.1, omega_rad_s=-0.5, done=False),
        _READING,
        ObservationBatch(
            run="run-7",
            k=17,
            t_s=8.5,
            poses=[RobotPose(robot=1, x=4.0, y=2.0, theta=3.0), _POSE],
            readings=[_READING, RobotReading(robot=2, gas=3.0, wind_rel_u=0.0, wind_rel_v=-1.5)],
        ),
        CommandBatch(
            run="run-7",
            k=17,
            commands=[
                Command(run="run-7", robot=1, k=17, v_m_s=0.1, omega_rad_s=-0.5),
                Command(run="run-7", robot=2, k=17, v_m_s=0.0, omega_rad_s=0.0, done=True),
            ],
        ),
        RobotTruth(
            robot=1,
            x=4.0,
            y=2.0,
            theta=3.0,
            conc=1.5e-3,
            gas=812.0,
            wind_u=-0.3,
            wind_v=0.02,
            home=False,
        ),
        Collision(a=0, b=None, x=6.9, y=2.2),
        TruthFrame(
            run="run-7",
            k=17,
            t_s=8.5,
            robots=[
                RobotTruth(
                    robot=0, x=5.0, y=1.0, theta=0.1, conc=0.0, gas=50.0, wind_u=-0.3, wind_v=0.0
                )
            ],
            collisions=[Collision(a=0, b=1, x=5.0, y=1.1)],
            n_puffs=900,
        ),
        TruthBatch(
            run="run-7",
            frames=[
                encode(TruthFrame(run="run-7", k=k, t_s=k / 2, robots=[], n_puffs=900))
                for k in (18, 19)
            ],
        ),
        RobotDropped(run="run-7", robot=3, k=40, reason="liveliness token lost"),
        RobotFinished(run="run-7", robot=1, k=42),
        BehaviourEvent(
            run="run-7",
            robot=1,
            k=17,
            t_s=8.5,
            old="track_in",
            new="track_out",
            x=4.0,
            y=2.0,
            t_l=4,
        ),
        TrackOutRecord(
            run="run-7",
            robot=1,
            index=2,
            method="cvtf",
            k_start=17,
            k_end=41,
            outcome="success",
            t_l=6,
            bias_rad=0.7853981633974483,
            branch="greedy",
            sign_flips=0,
            start=Point(x=4.0, y=2.0),
            end=Point(x=3.1, y=2.6),
            source_dist_start_m=3.0,
            source_dist_end_m=2.1,
            psi_l_rad=3.1,
            n_nearby=5,
            q_chosen=0.42,
            stored=True,
        ),
        PlumeFrame(
            run="run-7",
            k=40,
            t_s=20.0,
            x0_m=0.5,
            y0_m=0.5,
            cell_m=1.0,
            nx=3,
            ny=2,
            levels=bytes([0, 1, 128, 255, 7, 0]),
            c_floor_ppm=0.01,
            c_max_ppm=1000.0,
            wind_x0_m=1.0,
            wind_y0_m=1.0,
            wind_cell_m=2.0,
            wind_nx=2,
            wind_ny=1,
            wind_u=[0.5, -0.25],
            wind_v=[0.0, 0.125],
            n_puffs=812,
            c_peak_ppm=1250.5,
        ),
        *_vt_examples(),
    ]
    out = {str(m.model_dump()["kind"]): m for m in items}
    assert len(out) == len(items), "two examples of one kind"
    return out


def _vt_examples() -> list[Message]:
    item = VtItem(order=17_000_001, origin="r1", sx=4.0, sy=2.0, ex=3.1, ey=2.6, q=0.42)
    return [
        VtWrite(
            db="run-7-shared",
            k=41,
            actor="r1",
            seq=3,
            capacity=200,
            inserts=[
                VtInsert(order=41_000_001, origin="r1", sx=4.0, sy=2.0, ex=3.1, ey=2.6, q0=0.0)
            ],
            partials=[VtPartial(order=17_000_001, origin="r1", partial=0.125)],
        ),
        VtAck(db="run-7-shared", replica="vt0", actor="r1", seq=3),
        VtNear(x=4.0, y=2.0, r=0.5, k=41),
        VtNearReply(db="run-7-shared", replica="vt1", k=41, vts=[item]),
        VtStats(
            db="run-7-shared",
            replica="vt0",
            size=12,
            capacity=200,
            digest="9f2c",
            q_mean=0.1,
            q_min=-0.5,
            q_max=0.9,
            floor="3000001:r2",
            orphans=0,
            visible_k=41,
            held=1,
            caught_up=True,
        ),
        VtDump(db="run-7-shared", replica="vt0", part=0, parts=1, vts=[item]),
        VtDigest(db="run-7-shared", replica="vt2", digest="00ff", size=12, capacity=200),
        VtState(
            db="run-7-shared",
            replica="vt0",
            capacity=200,
            floor_order=3_000_001,
            floor_origin="r2",
            part=1,
            parts=2,
            inserts=[
                VtInsertRec(
                    order=41_000_001, origin="r1", k=41, sx=4.0, sy=2.0, ex=3.1, ey=2.6, q0=0.0
                )
            ],
            slots=[
                VtSlotRec(order=17_000_001, origin="r1", actor="r3", seq=2, k=40, partial=-0.25)
            ],
        ),
        VtWriteBatch(
            db="run-7-shared",
            writer="agents0-3f2a9c",
            capacity=200,
            writes=[
                VtOp(
                    k=41,
                    actor="r1",
                    seq=3,
                    inserts=[
                        VtInsert(
                            order=41_000_001, origin="r1", sx=4.0, sy=2.0, ex=3.1, ey=2.6, q0=0.0
                        )
                    ],
                    partials=[VtPartial(order=17_000_001, origin="r1", partial=0.125)],
                ),
                VtOp(
                    k=41,
                    actor="r3",
                    seq=7,
                    partials=[VtPartial(order=17_000_001, origin="r1", partial=-0.5)],
                ),
            ],
        ),
        VtAcks(
            db="run-7-shared",
            replica="vt0",
            writes=[VtWriteId(actor="r1", seq=3), VtWriteId(actor="r3", seq=7)],
        ),
    ]
