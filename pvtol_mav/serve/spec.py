"""The ``[serve]`` section: how the long-running service keeps the link and what starts a mission."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvtol_mav.errors import PvtolError


class ServeSpecError(PvtolError, ValueError):
    """A ``[serve]`` setting out of range."""


@dataclass(frozen=True)
class ServeSpec:
    link_silence_s: float = 3.0  # no autopilot HEARTBEAT for this long (vehicle time): the link is lost
    reconnect_min_s: float = 0.5  # wall-clock backoff for reopening a device that failed, doubling...
    reconnect_max_s: float = 10.0  # ...up to this
    mavlink_trigger: bool = True  # MAV_CMD_MISSION_START / MAV_CMD_NAV_LAND addressed to this component...
    gcs_sysids: tuple[int, ...] = (255,)  # ...from these ground-station system ids only (ArduPilot's SYSID_MYGCS)
    rc_channel: int = 0  # an RC switch: high (>= 1700 us) takes off, low (<= 1300 us) lands; 0: none
    max_missions: int = 0  # exit after this many missions (0: never); for test rigs and soaks
    status_file: str | None = None  # JSON the health check reads, rewritten every second

    def __post_init__(self) -> None:
        for name in ("link_silence_s", "reconnect_min_s", "reconnect_max_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.05 <= v <= 600.0):
                raise ServeSpecError(f"serve.{name} must be in [0.05, 600] s, got {v!r}")
        ids = self.gcs_sysids
        if isinstance(ids, int) or not isinstance(ids, (list, tuple)) or not ids or \
                not all(isinstance(i, int) and not isinstance(i, bool) and 1 <= i <= 255 for i in ids):  # fmt: skip
            raise ServeSpecError(f"serve.gcs_sysids must be a non-empty list of system ids in 1..255, got {ids!r}")
        object.__setattr__(self, "gcs_sysids", tuple(ids))
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ServeSpecError("serve.reconnect_max_s must be at least serve.reconnect_min_s")
        if not (self.rc_channel == 0 or 5 <= self.rc_channel <= 18):
            raise ServeSpecError(f"serve.rc_channel must be 0 (none) or 5..18, got {self.rc_channel!r}")
        if not 0 <= self.max_missions <= 1_000_000:
            raise ServeSpecError(f"serve.max_missions must be in 0..1000000, got {self.max_missions!r}")
