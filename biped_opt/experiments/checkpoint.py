"""One checkpoint for every long command: a folder of finished parts under one config hash.

The folder holds `meta.json` (the hash and the JSON config it was made from) and one `.npz` per
finished part (a chunk of a study or map, an optimiser state), each stamped with the hash. One
rule for all commands:

- `resume=True` continues only a checkpoint made by the same config: none there, or one made by
  another config, or a file that cannot be read, is a `ParamError` (one line, exit 2) naming the
  folder or the file and what to do instead;
- `resume=False` refuses a folder that holds an unfinished checkpoint unless `fresh=True`
  (nothing computed is deleted by accident);
- `finish()` removes the checkpoint once the outputs are written (a finished run leaves none).

`stored_config(folder)` reads the config back, so a command can resume from its name alone.
"""
from __future__ import annotations

import hashlib
import json
import pathlib
import shutil
from typing import Any, Mapping

import numpy as np

from biped_opt import io
from biped_opt.params import ParamError

META = "meta.json"


def config_hash(config: Mapping[str, Any]) -> str:
    """16 hex digits of the SHA-256 of the config as sorted JSON (what the numbers depend on)."""
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _read_meta(path: pathlib.Path) -> dict:
    try:
        meta = json.loads(path.read_text())
        if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
            raise KeyError
        meta["hash"] = str(meta["hash"])
        return meta
    except (OSError, ValueError, KeyError, TypeError):
        raise ParamError(f"checkpoint {str(path)!r} is corrupt; rerun with --fresh to start "
                         "over") from None


def stored_config(folder) -> dict:
    """The config a checkpoint in `folder` was made with (ParamError if there is none)."""
    path = pathlib.Path(folder) / META
    if not path.is_file():
        raise ParamError(f"--resume: no checkpoint in {str(path.parent)!r}")
    return _read_meta(path)["config"]


class Checkpoint:
    """Finished parts of one run, keyed by name (see the module docstring for the rules).

    Args:
      folder: the checkpoint folder (created if needed).
      config: JSON-serialisable dict of everything the numbers depend on.
      resume: continue the checkpoint in `folder`.
      fresh: discard a checkpoint in `folder` and start over.
    """

    def __init__(self, folder, config: Mapping[str, Any], *, resume: bool = False,
                 fresh: bool = False):
        self.folder = pathlib.Path(folder)
        self.config = json.loads(json.dumps(dict(config), sort_keys=True, default=str))
        self.hash = config_hash(self.config)
        meta = self.folder / META
        if resume:
            if not meta.is_file():
                raise ParamError(f"--resume: no checkpoint in {str(self.folder)!r}")
            old = _read_meta(meta)
            if old["hash"] != self.hash:
                diff = sorted(k for k in set(old["config"]) | set(self.config)
                              if old["config"].get(k) != self.config.get(k))
                raise ParamError(f"--resume: checkpoint {str(meta)!r} was made with other "
                                 f"settings ({', '.join(diff) or 'the model'}); rerun with "
                                 "--fresh to start over")
            return
        if self.folder.exists() and any(self.folder.iterdir()):
            if not fresh:
                raise ParamError(f"an unfinished run's checkpoint is in {str(self.folder)!r}; "
                                 "continue it with --resume or discard it with --fresh")
            shutil.rmtree(self.folder)
        io.write_json(meta, {"hash": self.hash, "config": self.config})

    def _path(self, name: str) -> pathlib.Path:
        return self.folder / f"{name}.npz"

    def names(self) -> list[str]:
        """Names of the finished parts, sorted."""
        return sorted(p.stem for p in self.folder.glob("*.npz"))

    def save(self, name: str, arrays: Mapping[str, np.ndarray]) -> None:
        """Store a finished part atomically, stamped with the config hash."""
        io.save_npz(self._path(name), {**arrays, "_hash": np.array(self.hash)})

    def load(self, name: str) -> dict[str, np.ndarray] | None:
        """A finished part, or None if it was not finished; ParamError if it is corrupt or
        belongs to another run."""
        path = self._path(name)
        if not path.is_file():
            return None
        try:
            z = io.load_npz(path)
        except Exception:  # noqa: BLE001 - numpy and zipfile raise several types for damage
            raise ParamError(f"checkpoint {str(path)!r} is corrupt; delete it to recompute "
                             "that part, or rerun with --fresh") from None
        if str(z.pop("_hash", "")) != self.hash:
            raise ParamError(f"checkpoint {str(path)!r} belongs to another run; rerun with "
                             "--fresh")
        return z

    def parts(self) -> dict[str, dict[str, np.ndarray]]:
        """Every finished part, {name: arrays}."""
        return {n: self.load(n) for n in self.names()}

    def finish(self) -> None:
        """Remove the checkpoint (call once the run's outputs are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)
