"""The wire contract: key expressions, message models and the one codec. Pure: no zenoh here."""

from protocol import messages as _messages
from protocol import vt as vt  # the VT store's messages: importing registers them
from protocol.base import PROTOCOL_VERSION, Message, Point
from protocol.batch import CommandBatch, ObservationBatch, RobotReading, TruthBatch
from protocol.codec import decode, encode, register, registered_kinds, to_wire, unpack
from protocol.errors import ErrorCode, ProtocolError
from protocol.fast import register as _fast_register
from protocol.keys import DEFAULT_KEYS, Keys, check_id
from protocol.messages import (
    AbortRun,
    BehaviourEvent,
    Collision,
    Command,
    ErrorReply,
    Observation,
    RobotDropped,
    RobotFinished,
    RobotPose,
    RobotSetup,
    RobotTruth,
    RunAccepted,
    RunEnded,
    RunRequest,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from protocol.scene import PlumeFrame

register(
    RobotPose,
    RunRequest,
    RunAccepted,
    RobotSetup,
    RunStarted,
    AbortRun,
    RunEnded,
    ErrorReply,
    Observation,
    Command,
    RobotTruth,
    Collision,
    TruthFrame,
    RobotDropped,
    BehaviourEvent,
    TrackOutRecord,
    RobotFinished,
    PlumeFrame,
    RobotReading,
    ObservationBatch,
    CommandBatch,
    TruthBatch,
)
_fast_register(
    ObservationBatch,
    CommandBatch,
    TruthFrame,
    TruthBatch,
    Observation,
    Command,
    # the robots' records and a drop, a few a cycle on the tracker's, viewer's and gateway's way
    BehaviourEvent,
    TrackOutRecord,
    RobotFinished,
    RobotDropped,
)
del _messages, _fast_register

__all__ = [
    "DEFAULT_KEYS",
    "PROTOCOL_VERSION",
    "AbortRun",
    "BehaviourEvent",
    "Collision",
    "Command",
    "CommandBatch",
    "ErrorCode",
    "ErrorReply",
    "Keys",
    "Message",
    "Observation",
    "ObservationBatch",
    "PlumeFrame",
    "Point",
    "ProtocolError",
    "RobotDropped",
    "RobotFinished",
    "RobotPose",
    "RobotReading",
    "RobotSetup",
    "RobotTruth",
    "RunAccepted",
    "RunEnded",
    "RunRequest",
    "RunStarted",
    "TrackOutRecord",
    "TruthBatch",
    "TruthFrame",
    "check_id",
    "decode",
    "encode",
    "register",
    "registered_kinds",
    "to_wire",
    "unpack",
]
