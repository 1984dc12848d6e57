"""A diagnostic service: ``python -m services.runtime.echo --id ID``.

It proves a process can hear, decode and answer on the bus, and is the far end of the bus
benchmarks and integration tests:

- ``<root>/v1/diag/echo/<id>/in`` (sub, never-drop): every payload is decoded with the codec,
  re-encoded and published on ``.../out`` (so a message that survives the trip was valid on both
  sides); a payload that fails to decode is answered on ``.../out`` with an ``ErrorReply``.
  With ``--raw`` the payload is forwarded untouched (pure transport measurement).
- ``<root>/v1/diag/echo/<id>/ping`` (queryable): replies the query's payload (or ``b"pong"``) on
  its own key; ``?fail=1`` replies with an error instead.
"""

from __future__ import annotations

import argparse

from protocol.codec import decode, encode
from protocol.errors import ErrorCode, ProtocolError
from protocol.keys import Keys
from protocol.messages import ErrorReply
from services.runtime.bus import IncomingQuery
from services.runtime.service import Main, ServiceContext, exit_process, run_service
from services.runtime.settings import add_session_args, settings_from_args


def echo_keys(keys: Keys, instance: str) -> tuple[str, str, str]:
    """(in, out, ping) keys of echo instance ``instance`` (``*`` for all instances)."""
    return (
        keys.echo_in(instance),
        keys.echo_out(instance),
        keys.echo_ping(instance),
    )


def make_main(raw: bool) -> Main:
    async def main(ctx: ServiceContext) -> None:
        key_in, key_out, key_ping = echo_keys(ctx.keys, ctx.instance)
        out = ctx.bus.publisher(key_out)

        async def on_ping(q: IncomingQuery) -> None:
            if q.parameters.get("fail"):
                q.reply_err(ErrorReply(code=ErrorCode.ASKED_TO_FAIL, message="ping?fail=1"))
            else:
                q.reply(key_ping, q.payload if q.payload is not None else b"pong")

        with out:
            async with (
                ctx.bus.queryable(key_ping, on_ping),
                ctx.bus.subscribe(key_in, policy="block") as sub,
            ):
                async for batch in sub.batches():
                    for sample in batch:
                        if raw:
                            await out.publish(sample.payload)
                            continue
                        try:
                            await out.publish(encode(decode(sample.payload)))
                        except ProtocolError as exc:
                            ctx.log.warning(
                                "bad payload", extra={"code": exc.code, "reason": exc.reason}
                            )
                            await out.publish(ErrorReply(code=exc.code, message=exc.reason[:4096]))

    return main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.runtime.echo", description=__doc__)
    add_session_args(parser)
    parser.add_argument("--raw", action="store_true", help="forward payloads without decoding")
    parser.add_argument("--shutdown-s", type=float, default=5.0, help="bound on a graceful stop, s")
    args = parser.parse_args(argv)
    return run_service(
        "echo",
        args.id,
        make_main(args.raw),
        settings_from_args(args),
        shutdown_s=args.shutdown_s,
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(main())
