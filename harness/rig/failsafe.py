"""The fail-safe: when to stop trusting the measurements, what to command then, and when to trust them again.

Per period the loop tells `tick` whether a fresh measurement frame arrived. Up to stale_after - 1 periods
without one, the last output is held (the law is not stepped on old data); at stale_after the fail-safe engages:
the output goes to the safe value, at once or along a ramp, and the law's state is frozen. It releases after
resume_after fresh frames in a row; the law then continues from its frozen state ("hold") or from the state
after initialization ("reset", always after a fault of the FMU itself, which leaves its state unknown).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

RUN, HOLD, SAFE = "run", "hold", "safe"


@dataclass
class FailSafe:
    stale_after: int
    resume_after: int
    safe_value: float
    ramp_steps: int  # 0: at once
    on_resume: str = "hold"
    engaged: bool = False
    missing: int = 0  # periods since the last fresh frame
    fresh_in_row: int = 0
    since_engaged: int = 0
    ramp_from: list = field(default_factory=list)
    needs_reset: bool = False
    events: list = field(default_factory=list)  # {"time_s", "event", "reason"}
    safe_periods: int = 0

    def tick(self, fresh: bool, t: float) -> str:
        """RUN (step the law with the fresh frame), HOLD (keep the last output) or SAFE (the safe output)."""
        if fresh:
            self.missing = 0
            self.fresh_in_row += 1
        else:
            self.missing += 1
            self.fresh_in_row = 0
        if not self.engaged:
            if fresh:
                return RUN
            if self.missing >= self.stale_after:
                self.engage(t, f"no fresh measurement for {self.missing} periods")
                return SAFE
            return HOLD
        if self.fresh_in_row >= self.resume_after:
            self.engaged = False
            self.needs_reset = self.needs_reset or self.on_resume == "reset"
            self.events.append({"time_s": t, "event": "released", "reason": f"{self.fresh_in_row} fresh "
                                f"measurements in a row; the law {'reset' if self.needs_reset else 'continues'}"})
            return RUN
        return SAFE

    def engage(self, t: float, reason: str, fault: bool = False) -> None:
        """Into fail-safe (again): `fault` marks an error of the FMU, after which the law restarts from reset."""
        if not self.engaged:
            self.engaged, self.since_engaged = True, 0
            self.events.append({"time_s": t, "event": "engaged", "reason": reason})
        self.fresh_in_row = 0
        self.needs_reset = self.needs_reset or fault

    def output(self, last: list[float]) -> list[float]:
        """The safe output of this period, ramped from `last` (what was sent before engaging)."""
        if self.since_engaged == 0:
            self.ramp_from = [v if math.isfinite(v) else self.safe_value for v in last]
        self.since_engaged += 1
        self.safe_periods += 1
        share = 0.0 if self.ramp_steps == 0 else max(0.0, 1.0 - self.since_engaged / self.ramp_steps)
        return [self.safe_value + (v - self.safe_value) * share for v in self.ramp_from]
