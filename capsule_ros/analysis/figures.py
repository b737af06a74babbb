"""The one figure helper of the analysis plots: a headless pyplot and a save that closes."""
from __future__ import annotations

from pathlib import Path

__all__ = ['pyplot', 'save']


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def save(fig, path: str | Path, dpi: int = 110) -> Path:
    """``tight_layout``, write ``path`` (parents created), close the figure; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
