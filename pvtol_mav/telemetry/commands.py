"""The gate every MQTT command passes: retained → refused; signed (when a key is set) → verified; rate-limited;
then acted on. Every payload gets an outcome, counted by class, and an answer on ``events`` — at most once per
burst for what is refused in a flood. Nothing here raises on input, and nothing does I/O: answers go to
``emit``, which only queues them.

Answers to authenticated commands are always sent (their rate is the operator's, bounded by the command limit);
the others share a budget of twice the command rate, and what is over it is counted (``unanswered``) and said in
the next answer (its ``unanswered`` field). ``land``, ``hold`` and ``abort`` are never refused by the rate limit:
a flood cannot delay the operator's stop (the flight makes a repeated one change nothing).
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Callable
from typing import Any

from pvtol_mav.telemetry.auth import CommandAuth, is_envelope
from pvtol_mav.telemetry.ratelimit import TokenBucket
from pvtol_mav.telemetry.schema import REJECT_CLASSES, Command, CommandError, load_json_object, parse_command

CommandHandler = Callable[[Command], "str | None"]
Emit = Callable[..., None]  # emit(kind, detail, **extra)

STOP_COMMANDS = ("land", "hold", "abort")
BURST_GAP_S = 1.0  # a refusal this long after the last one over the limit starts a new burst (answered again)
MAX_RETAINED_SEEN = 1024


def command_counters() -> dict[str, int]:
    names = ["commands_received", "commands", "rejected", "unanswered", "errors"]
    return dict.fromkeys(names + [f"rejected_{c}" for c in REJECT_CLASSES], 0)


class CommandGate:
    def __init__(
        self,
        emit: Emit,
        counters: dict[str, int],
        *,
        fence: tuple[float, float],
        auth: CommandAuth | None = None,
        require_auth: bool = False,
        rate_hz: float = 10.0,
        burst: int = 20,
        logger: logging.Logger | None = None,
        wall: Callable[[], float] = time.time,
        mono: Callable[[], float] = time.monotonic,
    ) -> None:
        self.emit, self.counters, self.fence = emit, counters, fence
        for k, v in command_counters().items():
            counters.setdefault(k, v)
        self.auth = auth
        self.require_auth = require_auth or auth is not None
        self.bucket = TokenBucket(rate_hz, burst)
        self.answers = TokenBucket(2.0 * rate_hz, 2 * burst)
        self.log = logger or logging.getLogger(__name__)
        self.wall, self.mono = wall, mono
        self._last_limited_s = -1e18
        self._withheld = 0
        self._retained_seen: set[bytes] = set()

    def handle(self, payload: bytes, on_command: CommandHandler, *, retained: bool = False) -> None:
        """One message from the command topic: acted on, or refused with a reason; never raises."""
        self.counters["commands_received"] += 1
        cmd: Command | None = None
        try:
            if retained:
                self._retained(payload)
                return
            cmd = self._parse(payload)
        except CommandError as exc:
            self._refuse(exc, trusted=False)
            return
        except Exception as exc:  # a bug, not an input: the path goes on, the bug is logged and counted
            self.counters["errors"] += 1
            self.log.exception("MQTT command: parsing failed")
            self._refuse(CommandError(f"internal error: {type(exc).__name__}", "error"), trusted=False)
            return
        trusted = cmd.nonce is not None
        now = self.mono()
        if not self.bucket.take(now) and cmd.cmd not in STOP_COMMANDS:
            self._limited(now, cmd, trusted)
            return
        try:
            refusal = on_command(cmd)
        except Exception as exc:
            self.counters["errors"] += 1
            self.log.exception("MQTT command %s: the handler failed", cmd.cmd)
            refusal = f"internal error: {type(exc).__name__}"
            self._refuse(CommandError(refusal, "error"), trusted, cmd.nonce)
            return
        if refusal is not None:
            self._refuse(CommandError(refusal, "refused"), trusted, cmd.nonce)
            return
        self.counters["commands"] += 1
        self.log.info("MQTT command %s acted on%s", cmd.cmd, " (signed)" if trusted else "")
        self._answer("command", cmd.cmd, trusted, nonce=cmd.nonce)

    # ---- outcomes -------------------------------------------------------------------------------------------
    def _parse(self, payload: bytes) -> Command:
        doc = load_json_object(payload)
        if is_envelope(doc):
            if self.auth is None:
                raise CommandError("a signed command, and this vehicle has no command key to check it",
                                   "unauthenticated")  # fmt: skip
            return self.auth.open(doc, *self.fence, now_s=self.wall())
        if self.require_auth:
            raise CommandError("commands must be signed with the operator's key (pvtol-mav command ...)",
                               "unauthenticated")  # fmt: skip
        return parse_command(payload, *self.fence)

    def _retained(self, payload: bytes) -> None:
        """A retained message is what the broker kept, not what the operator sends now: never acted on; answered
        the first time this process sees it (the broker sends it again on each reconnection)."""
        digest = hashlib.sha256(payload).digest()
        if digest in self._retained_seen:
            self._count("retained")
            return
        if len(self._retained_seen) < MAX_RETAINED_SEEN:
            self._retained_seen.add(digest)
        raise CommandError("a retained message is never a command (clear it: mosquitto_pub -r -n -t <topic>)",
                           "retained")  # fmt: skip

    def _count(self, kind: str) -> None:
        self.counters["rejected"] += 1
        self.counters[f"rejected_{kind}"] += 1

    def _refuse(self, exc: CommandError, trusted: bool, nonce: str | None = None) -> None:
        self._count(exc.kind)
        if self._answer("rejected", str(exc), trusted, reason=exc.kind, nonce=nonce or exc.nonce):
            self.log.warning("MQTT command rejected (%s): %s", exc.kind, exc)

    def _limited(self, now: float, cmd: Command, trusted: bool) -> None:
        self._count("rate_limited")
        new_burst = now - self._last_limited_s > BURST_GAP_S
        self._last_limited_s = now
        if new_burst:
            b = self.bucket
            detail = (f"rate limited: over {b.rate_hz:g} commands/s (burst {b.burst}); the excess is refused and "
                      "counted, and answered once per burst")  # fmt: skip
            if self._answer("rate_limited", detail, trusted, reason="rate_limited", nonce=cmd.nonce):
                self.log.warning("MQTT commands rate limited (%s, ...)", cmd.cmd)
        else:
            self._withhold()

    def _withhold(self) -> None:
        self.counters["unanswered"] += 1
        self._withheld += 1

    def _answer(self, kind: str, detail: str, trusted: bool, **extra: Any) -> bool:
        if not trusted and not self.answers.take(self.mono()):
            self._withhold()
            return False
        fields = {k: v for k, v in extra.items() if v is not None}
        if self._withheld:
            fields["unanswered"], self._withheld = self._withheld, 0
        self.emit(kind, detail, **fields)
        return True

    def summary(self) -> dict[str, int]:
        """The counts for the retained status: accepted, refused (all classes), of which rate-limited."""
        c = self.counters
        return {"received": c["commands_received"], "accepted": c["commands"], "rejected": c["rejected"],
                "rate_limited": c["rejected_rate_limited"], "unanswered": c["unanswered"]}  # fmt: skip
