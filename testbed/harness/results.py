"""RunResult: the time series, metrics and metadata of one simulation run, saved and loaded.

A result is one ``.npz`` file: every time series as an array, plus one JSON document
(``__meta__``) with scenario, controller, plant, exit status, configuration, seed, metrics and
provenance (package versions, git commit), so any figure can be traced to the run that made it.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from testbed.core import ExitStatus, TestbedError


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, ExitStatus):
        return value.value
    if isinstance(value, float) and not np.isfinite(value):
        return None if np.isnan(value) else ("inf" if value > 0 else "-inf")
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return repr(value)


def _metric_from_json(value: Any) -> Any:
    """Undo :func:`_jsonable` for a metric: None -> NaN, "inf"/"-inf" -> ±inf."""
    if value is None:
        return float("nan")
    if value in ("inf", "-inf"):
        return float(value)
    return float(value) if isinstance(value, (int, float)) else value


@dataclass
class RunResult:
    """One run. ``series`` maps a name to an array whose first axis is the sample index;
    ``series['time']`` [s] is the physics-step time base of ``state`` and ``command``;
    controller-rate series carry their own ``*_time``."""

    scenario: str
    controller: str
    plant: str
    status: ExitStatus
    reason: str
    seed: int
    config: dict[str, Any]
    series: dict[str, np.ndarray]
    metrics: dict[str, float] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def finished(self) -> bool:
        return self.status is ExitStatus.FINISHED

    @property
    def duration(self) -> float:
        t = self.series.get("time")
        return float(t[-1]) if t is not None and len(t) else 0.0

    def meta(self) -> dict[str, Any]:
        return _jsonable(
            {
                "scenario": self.scenario,
                "controller": self.controller,
                "plant": self.plant,
                "status": self.status,
                "reason": self.reason,
                "seed": self.seed,
                "config": self.config,
                "metrics": self.metrics,
                "metadata": self.metadata,
            }
        )

    def save(self, path: str | Path) -> Path:
        """Write to ``path`` (``.npz`` added if missing); the folder must exist."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
        if not path.parent.is_dir():
            raise TestbedError(
                f"cannot save the result: folder {path.parent} does not exist; create it or choose another --out"
            )
        meta = json.dumps(self.meta(), indent=1)
        _savez_fast(path, {"__meta__": np.array(meta), **self.series})
        return path

    @classmethod
    def load(cls, path: str | Path) -> RunResult:
        path = Path(path)
        if not path.is_file():
            raise TestbedError(f"no result file at {path}")
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["__meta__"]))
            series = {k: data[k] for k in data.files if k != "__meta__"}
        return cls(
            scenario=meta["scenario"],
            controller=meta["controller"],
            plant=meta["plant"],
            status=ExitStatus(meta["status"]),
            reason=meta["reason"],
            seed=meta["seed"],
            config=meta["config"],
            series=series,
            metrics={k: _metric_from_json(v) for k, v in meta["metrics"].items()},
            metadata=meta["metadata"],
        )


def _savez_fast(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez_compressed(path, **arrays)`` at deflate level 1 instead of numpy's 6: the same
    file format (``np.load`` reads it as it is), 0.13 s instead of 0.22 s for a 20 s flight's 5.4 MB
    of series, 2 % larger (float series compress little at any level)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=True)  # as numpy's savez
