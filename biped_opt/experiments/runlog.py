"""An optimiser run's history, checkpointed after every generation (search and one body).

The optimiser state, the history records and the elapsed wall time are one part ("state") of
a `Checkpoint`, written atomically after every generation, so a resumed run continues the
state bit for bit and its history and wall time where they stopped.
"""
from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from biped_opt import optim
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.params import ParamError

PART = "state"
_HISTORY, _ELAPSED = "run.history", "run.elapsed_s"


class RunLog:
    """The generations of one optimiser run so far, kept in the checkpoint part `part` (one
    part per search of a batch).

    Attributes:
      state: the optimiser state to continue from (None for a fresh run).
      history: one dict per finished generation (python scalars, plus wall_s).
    """

    def __init__(self, ck: Checkpoint, resume: bool, part: str = PART):
        self.ck, self.part = ck, part
        self.state: Any = None
        self.history: list[dict] = []
        elapsed = 0.0
        z = ck.load(part) if resume else None
        if z is not None:
            try:
                self.history = json.loads(str(z.pop(_HISTORY)))
                elapsed = float(z.pop(_ELAPSED))
                self.state = optim.state_from_arrays(z)
            except (KeyError, ValueError, TypeError):
                raise ParamError(f"checkpoint {str(ck.folder / (part + '.npz'))!r} is corrupt; "
                                 "rerun with --fresh to start over") from None
        self._t0 = time.perf_counter() - elapsed

    @property
    def evaluations(self) -> int:
        """Candidates evaluated so far (0 for a fresh run)."""
        return int(self.history[-1]["evaluations"]) if self.history else 0

    def wall_s(self) -> float:
        """Seconds of this run so far, over all its sessions."""
        return time.perf_counter() - self._t0

    def add(self, state, record: dict, **extra) -> dict:
        """Append a generation's record (with wall_s and `extra`) and checkpoint `state`."""
        rec = {k: (v.item() if hasattr(v, "item") else v) for k, v in record.items()}
        rec["wall_s"] = self.wall_s()
        rec.update(extra)
        self.history.append(rec)
        self.ck.save(self.part, {**optim.state_to_arrays(state),
                            _HISTORY: np.array(json.dumps(self.history)),
                            _ELAPSED: np.array(rec["wall_s"])})
        return rec
