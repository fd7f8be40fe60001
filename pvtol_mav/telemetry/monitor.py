"""``pvtol-mav monitor``: a live terminal view of the vehicles publishing under a prefix."""

from __future__ import annotations

import asyncio
import json
import sys
import time
from typing import Any, TextIO

from pvtol_mav.telemetry.mqtt import broker_address


def render(vehicles: dict[str, dict[str, Any]]) -> str:
    head = f"{'vehicle':<10} {'online':<7} {'armed':<6} {'mode':<14} {'phase':<12} {'t [s]':>8} {'lateral':>8} " \
           f"{'up':>7} {'roll':>7} {'failsafe':<16} last event"  # fmt: skip
    lines = [head, "-" * len(head)]
    for vid in sorted(vehicles):
        v = vehicles[vid]
        st, ss = v.get("state", {}), v.get("status", {})
        pos, att = st.get("position_m", {}), st.get("attitude_rad", {})

        def num(x: Any, fmt: str) -> str:
            return format(x, fmt) if isinstance(x, (int, float)) else "-"

        lines.append(
            f"{vid:<10} {ss.get('online', '-')!s:<7} {ss.get('armed', '-')!s:<6} {ss.get('mode', '-')!s:<14} "
            f"{st.get('phase', ss.get('phase', '-'))!s:<12} {num(st.get('t_s'), '8.2f')} "
            f"{num(pos.get('lateral'), '8.3f')} {num(pos.get('up'), '7.3f')} "
            f"{num(att.get('roll', 0) * 57.29578 if 'roll' in att else None, '7.2f')} "
            f"{ss.get('failsafe') or '-'!s:<16} {v.get('event', '')}"
        )
    return "\n".join(lines)


async def monitor(url: str, prefix: str = "pvtol", duration_s: float | None = None, out: TextIO = sys.stdout,
                  username: str | None = None, password: str | None = None) -> int:  # fmt: skip
    import aiomqtt

    addr = broker_address(url)
    vehicles: dict[str, dict[str, Any]] = {}
    end = None if duration_s is None else time.monotonic() + duration_s
    tty = out.isatty()

    async def refresh() -> None:
        while True:
            text = render(vehicles)
            out.write(("\x1b[H\x1b[2J" if tty else "") + text + "\n")
            out.flush()
            await asyncio.sleep(0.5)

    painter = asyncio.create_task(refresh())
    try:
        while end is None or time.monotonic() < end:
            try:
                async with aiomqtt.Client(addr.host, addr.port, username=username or addr.username,
                                          password=password or addr.password, timeout=5) as client:  # fmt: skip
                    await client.subscribe(f"{prefix}/+/state")
                    await client.subscribe(f"{prefix}/+/status")
                    await client.subscribe(f"{prefix}/+/events")
                    async with asyncio.timeout(None if end is None else max(0.0, end - time.monotonic())):
                        async for m in client.messages:
                            parts = str(m.topic).split("/")
                            try:
                                doc = json.loads(m.payload)
                            except ValueError:
                                continue
                            v = vehicles.setdefault(parts[-2], {})
                            if parts[-1] == "events" and isinstance(doc, dict):
                                v["event"] = f"{doc.get('kind')}: {doc.get('detail')}"
                            elif isinstance(doc, dict):
                                v[parts[-1]] = doc
            except TimeoutError:
                break
            except aiomqtt.MqttError as exc:
                out.write(f"broker: {exc}; retrying\n")
                await asyncio.sleep(1.0)
    finally:
        painter.cancel()
        out.write(render(vehicles) + "\n")
    return 0
