"""`TwinState`: a saved state of the twin, to restore a settled bed or to branch a trial from the middle of a task.

Why the whole `MjData` and not only `mj_getState(mjSTATE_INTEGRATION)`: the integration state is all `mj_step`
needs, but what the env reads between steps (the TCP pose, the wrist F/T, ground truth, the camera's scene) are
quantities derived by the last step's forward pass from the state *before* its integration. Restoring the
integration state and calling `mj_forward` would recompute them from the state after it, a different number in
the last bits. Copying the whole data (`mj_copyData`) brings both back as they were, so a restored run continues
bit for bit. Beside it: the placed config (container positions), the sim's phase, the arm driver's Python state
(set-point, target, wrench, the impedance controller's cached dynamics) and the env's counters and held frame.

`to_bytes()`/`from_bytes()` pickle it: a saved state travels to Ray workers on other nodes as plain bytes (about
1 MB for 40 balls, 3.5 MB for 300 with the arena of contacts). Restore a state only into an env of the same scene
(`base_key`: the config the env was built from).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from typing import Any

from ..errors import OneShotError

STATE_FORMAT = "oneshot-lerobot twin state v1"


class TwinStateError(OneShotError, ValueError):
    """A saved twin state that cannot be restored here (another scene, another format): one line."""


@dataclass(frozen=True)
class TwinState:
    """One instant of the twin (see the module doc). `env` is empty for a settled bed (the env's counters start)."""

    base_key: str  # repr of the config the env was built from: the model the data belongs to
    data: Any  # mujoco.MjData, a copy
    cfg: Any  # the placed TwinConfig (containers where this episode put them)
    phase: str
    arm: dict[str, Any]
    env: dict[str, Any] = field(default_factory=dict)

    def to_bytes(self) -> bytes:
        return pickle.dumps({"format": STATE_FORMAT, "state": self}, protocol=pickle.HIGHEST_PROTOCOL)

    @classmethod
    def from_bytes(cls, blob: bytes) -> TwinState:
        try:
            payload = pickle.loads(blob)
        except Exception as exc:  # noqa: BLE001 - truncated or foreign bytes
            raise TwinStateError(f"not a saved twin state ({type(exc).__name__}): pass the bytes a trial "
                                 "captured") from None
        if not isinstance(payload, dict) or payload.get("format") != STATE_FORMAT:
            raise TwinStateError(f"not a saved twin state of format {STATE_FORMAT!r}: capture it again with this "
                                 "version")
        return payload["state"]
