"""``capsule-ros demo``: the main job (closed loop on the Fig. 6 set-up, then its analysis)."""
from __future__ import annotations

__all__ = ['register']


def register(sub) -> None:
    from .. import demo
    p = sub.add_parser('demo', help='closed-loop run of the whole system on the two-fold set-up of '
                                    'Fig. 6 (fold_climber), then a summary, a plot and an animation')
    demo.add_arguments(p)
    p.set_defaults(func=demo.run)
