"""``capsule-ros run``: simulator, coil driver and recorder together, where ``ros2 launch`` is absent."""
from __future__ import annotations

__all__ = ['register']


def register(sub) -> None:
    """Add ``run`` to the ``capsule-ros`` parser (the launcher needs ROS only when it runs)."""
    from .. import launcher
    p = sub.add_parser('run', help='start simulator, coil driver and recorder together '
                                   '(where ros2 launch is not available)')
    launcher.add_arguments(p)
    p.set_defaults(func=launcher.run)
