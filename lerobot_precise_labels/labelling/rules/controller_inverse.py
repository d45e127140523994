"""``controller_inverse`` (the default rule): the setpoint the test robot's PD controller needs
to follow the realised trajectory.

A TD action is what the robot was *told*, not where it went: robosuite's OSC_POSE is a PD law
on a unit-mass task space, ``x'' = kp (g - x) - kd x'`` with ``kd = 2 zeta sqrt(kp)``, the goal
``g`` held for the substeps of one control period. Solved for the goal, ``g = x + (x'' + kd x')
/ kp``, with the derivatives taken mid-interval (the goal is held over [t, t+1]), for position
and for rotation in the world-frame tangent space. The gains and rate come from the robot's
controller table in the contract (data: no simulator). The trajectory is smoothed by a local
polynomial (Savitzky-Golay), which keeps a step much sharper than a moving average of the same
noise reduction.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from lerobot_precise_labels.contract import controller_gains
from lerobot_precise_labels.labelling.rules.base import ActionRuleConfig
from lerobot_precise_labels.labelling.rules.window import WindowFilter


@ActionRuleConfig.register_subclass("controller_inverse")
@dataclass
class ControllerInverseConfig(ActionRuleConfig):
    """The setpoint that the test robot's PD controller needs to follow the trajectory."""

    # whose controller: the rollout arm's robosuite OSC_POSE config supplies kp, damping ratio
    # and the control rate (the contract's table of them), unless the gains are given here
    robot: str = "panda"
    kp: float | None = None
    damping_ratio: float | None = None
    control_freq_hz: float | None = None
    # The derivatives come from a local least-squares polynomial (Savitzky-Golay) through this
    # many frames, centred on t+1/2 (even, >= 4; 4 with polyorder 3 interpolates: no smoothing).
    # Measured on Panda TD (docs/results/2026-12-15-executability.md): on true poses 8 frames cost about 0.1 mm of median
    # setpoint error; with 1 mm of pose noise they cut the setpoint noise several-fold.
    smoothing_window_frames: int = 8
    smoothing_polyorder: int = 3

    def validate(self) -> None:
        super().validate()
        w, p = self.smoothing_window_frames, self.smoothing_polyorder
        if w < 4 or w % 2:
            raise ValueError(f"--labeller.action.smoothing_window_frames must be even and >= 4, got {w}")
        if not 2 <= p < w:
            raise ValueError(f"--labeller.action.smoothing_polyorder must be in [2, {w - 1}], got {p}")
        for name in ("kp", "damping_ratio", "control_freq_hz"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"--labeller.action.{name} must be > 0, got {value}")

    def resolved(self) -> ControllerInverseConfig:
        """A copy with the gains read from the robot's controller table where not given."""
        if None not in (self.kp, self.damping_ratio, self.control_freq_hz):
            return self
        gains = controller_gains(self.robot)
        return replace(self,
                       kp=self.kp if self.kp is not None else gains.kp,
                       damping_ratio=self.damping_ratio if self.damping_ratio is not None else gains.damping_ratio,
                       control_freq_hz=self.control_freq_hz if self.control_freq_hz is not None else gains.control_freq_hz)

    def window_filter(self) -> WindowFilter:
        """``g = x + (x'' + kd x') / kp`` at mid-interval t+1/2, as weights over neighbouring frames.

        The goal is held over [t, t+1], so the law is evaluated where its effect is centred: the
        pose, velocity and acceleration at t + 1/2 of the local polynomial through the (smoothed)
        trajectory. With window 4 and polyorder 3 the polynomial interpolates frames t-1 .. t+2,
        close to the mid-interval finite differences ``x' = (x[t+1] - x[t]) / dt`` and
        ``x'' = (x[t+2] - x[t+1] - x[t] + x[t-1]) / (2 dt^2)``.
        """
        c = self.resolved()
        c.validate()
        dt = 1.0 / c.control_freq_hz
        kd = 2.0 * c.damping_ratio * np.sqrt(c.kp)
        h = c.smoothing_window_frames // 2
        offsets = np.arange(-h + 1, h + 1)  # frames t-h+1 .. t+h, centred on t + 1/2
        s = offsets - 0.5
        coeffs = np.linalg.pinv(np.vander(s, c.smoothing_polyorder + 1, increasing=True))
        x, v, a = coeffs[0], coeffs[1] / dt, 2.0 * coeffs[2] / dt**2  # value, slope, curvature at s = 0
        w = x + (a + kd * v) / c.kp
        # weights on offsets relative to t; offset 0 contributes nothing (its local coordinate is 0)
        return WindowFilter(offsets=offsets, position_weights=w, rotation_weights=w)

    def describe(self) -> str:
        c = self.resolved()
        return (f"the setpoint that the {c.robot}'s PD pose controller (kp {c.kp}, damping ratio {c.damping_ratio}, "
                f"{c.control_freq_hz} Hz) needs to follow the estimated trajectory")
