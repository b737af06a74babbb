"""Controller logic of the example ``fold_climber`` (no ROS here: testable on its own).

The rule, in simulation time:

* **cruise**: drive at ``cruise_amplitude`` / ``cruise_duty``.
* **stall**: while in contact with a fold that resists (``-F_x > contact_force``
  within the last ``stall_window``),
  if the capsule advanced less than ``stall_distance`` over the last
  ``stall_window`` seconds, raise the amplitude by ``amplitude_step``, up to
  ``max_amplitude``; at the maximum, raise the duty cycle by ``duty_step`` up to
  ``max_duty``.  After a raise the next one waits a whole ``stall_window``.
* **over the crest**: as soon as the fold pushes the capsule forward
  (``F_x > contact_force``, it is past the crest) or no resisting contact was
  seen for a whole ``stall_window`` (it bounced off, or left the fold), return
  to cruise.  The vibro-impact gait bounces on and off the fold every period,
  so "in contact" means "resisting contact within the last window".  With Coulomb friction a drive kept high on flat tissue would
  accelerate the capsule without bound, so the controller never stays raised
  longer than it needs.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class ClimberSettings:
    frequency: float = 20.0          #: excitation frequency [Hz]
    cruise_amplitude: float = 0.015  #: P_d on flat tissue [N]
    cruise_duty: float = 0.3
    max_amplitude: float = 0.040     #: never exceeded [N]
    amplitude_step: float = 0.002    #: [N]
    max_duty: float = 0.4
    duty_step: float = 0.05
    stall_window: float = 0.5        #: [s of simulation time]
    stall_distance: float = 0.2e-3   #: progress below this over a window is a stall [m]
    contact_force: float = 1e-3      #: |F_x| above this is contact with a fold [N]

    def __post_init__(self) -> None:
        for name in ('frequency', 'cruise_amplitude', 'max_amplitude', 'amplitude_step',
                     'duty_step', 'stall_window', 'stall_distance', 'contact_force'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be a positive finite number, got {v!r}')
        for name in ('cruise_duty', 'max_duty'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v < 1.0):
                raise ValueError(f'{name} must be in (0, 1), got {v!r}')
        if self.cruise_amplitude > self.max_amplitude:
            raise ValueError('cruise_amplitude must not exceed max_amplitude')
        if self.cruise_duty > self.max_duty:
            raise ValueError('cruise_duty must not exceed max_duty')


@dataclass(frozen=True)
class Command:
    amplitude: float
    duty_cycle: float
    frequency: float
    mode: str   #: 'cruise' or 'climb'


class FoldClimber:
    """Feed it (t, x_c, F_x) samples; it answers the excitation to apply."""

    def __init__(self, settings: ClimberSettings = ClimberSettings()) -> None:
        self.s = settings
        self.reset()

    def reset(self) -> None:
        s = self.s
        self.command = Command(s.cruise_amplitude, s.cruise_duty, s.frequency, 'cruise')
        self._history: deque[tuple[float, float]] = deque()
        self._last_raise = -math.inf
        self._last_contact = -math.inf
        self.raises = 0
        self.crossings = 0

    def update(self, t: float, x_c: float, f_x: float) -> Command:
        s = self.s
        if not (math.isfinite(t) and math.isfinite(x_c) and math.isfinite(f_x)):
            return self.command          # refuse non-finite input: keep the last command
        h = self._history
        if h and t < h[-1][0]:
            h.clear()                    # time went back (reset): start afresh
            self._last_raise = -math.inf
        h.append((t, x_c))
        while len(h) > 2 and h[1][0] <= t - s.stall_window:
            h.popleft()
        resisting = -f_x > s.contact_force
        if resisting:
            self._last_contact = t
        cmd = self.command
        past_crest = f_x > s.contact_force
        contact_gone = t - self._last_contact > s.stall_window
        if cmd.mode == 'climb' and (past_crest or contact_gone):
            # the fold pushes it forward (past the crest) or it has left the fold: cruise
            self.crossings += 1
            self.command = Command(s.cruise_amplitude, s.cruise_duty, s.frequency, 'cruise')
            self._last_raise = t
            return self.command
        full_window = h[0][0] <= t - s.stall_window + 1e-12
        stalled = full_window and (x_c - h[0][1]) < s.stall_distance
        in_contact = t - self._last_contact <= s.stall_window
        if in_contact and stalled and t - self._last_raise >= s.stall_window - 1e-12:
            amp, duty = cmd.amplitude, cmd.duty_cycle
            if amp + 1e-15 < s.max_amplitude:
                amp = min(s.max_amplitude, amp + s.amplitude_step)
            elif duty + 1e-15 < s.max_duty:
                duty = min(s.max_duty, duty + s.duty_step)
            self.command = Command(amp, duty, s.frequency, 'climb')
            self._last_raise = t
            self.raises += 1
        return self.command
