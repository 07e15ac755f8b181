"""A PI law on the tracking error with rate feedback, as an external hysteron controller.

The default plant (the seed's §5.5.1 example, ẍ = 5x + 7ẋ + u) is unstable, so a pure PI cannot
hold it: the law adds feedback of the measured rate ẏ. It drives the field directly (no
inverse filter: the hysteresis is left to the integrator), so it tracks worse than the Rust
laws with their HEM inverse; it is a template, not a rival. Gains in V/m per unit of y:

    v = kp·(r − y) + ki·∫(r − y) dt − kd·ẏ,   clamped to ±field_max

Run it from the repository root, with iceoryx2's Python package in the interpreter
(`python3 -m venv .venv && .venv/bin/pip install iceoryx2==0.10.0`, then activate it):

    hysteron up examples/python/pi_controller.toml
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from hysteron_external import NAN, serve  # noqa: E402


class PiWithRateFeedback:
    def __init__(self, kp=4.0e5, ki=2.0e5, kd=1.5e5, field_max=1.8e6):
        self.kp, self.ki, self.kd, self.field_max = kp, ki, kd, field_max
        self.integral = 0.0

    def _clamp(self, v):
        return max(-self.field_max, min(self.field_max, v))

    def step(self, obs):
        e = obs.r - obs.y
        unclamped = self.kp * e + self.ki * (self.integral + e * obs.period_s) - self.kd * obs.ydot
        v = self._clamp(unclamped)
        if v == unclamped:  # anti-windup: integrate only while the field is not clamped
            self.integral += e * obs.period_s
        return v, NAN, obs.r, NAN

    def track(self, obs):
        """Another law drove with obs.applied_v: set the integral so this law's field matches it
        (bumpless back-calculation)."""
        e = obs.r - obs.y
        if self.ki > 0.0:
            self.integral = (obs.applied_v - self.kp * e + self.kd * obs.ydot) / self.ki - e * obs.period_s


if __name__ == "__main__":
    serve(PiWithRateFeedback())
