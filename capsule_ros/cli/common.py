"""What several subcommands share: the ``--config``/``--set`` options and the CSV writer."""
from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Sequence

import numpy as np

from ..config import load_capsule_params, parse_overrides
from ..model.params import CapsuleParams

__all__ = ['add_config', 'params_from_args', 'write_csv']


def add_config(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeatable ``--set NAME=VALUE``."""
    p.add_argument('--config', metavar='FILE', help='ROS 2 parameters file (default: config/default.yaml)')
    p.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                   help='override a parameter, e.g. --set folds.height=[0.0033] (repeatable)')


def params_from_args(args: argparse.Namespace) -> CapsuleParams:
    """The model parameters named by ``--config`` and ``--set``."""
    return load_capsule_params(args.config, parse_overrides(args.set))


def write_csv(path: str | Path, header: Sequence[str], columns: Sequence[np.ndarray]) -> Path:
    """Columns of floats to ``path`` (``repr`` precision), parents created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in zip(*columns):
            w.writerow([repr(float(v)) for v in row])
    return path
