"""Cross-check with the project's own Vehicle FMU: the same manoeuvre on the real model.

Two instances of ``Vehicle.fmu`` (follower and leader) are stepped by fmpy with the worst-case
commands: the leader brakes at once, the follower holds ``a_react`` for the reaction time
and then brakes. The FMU integrates each sub-step exactly and locates stops, so the only
approximation is sampling the gap at the communication step ``dt`` (error at most
``|relative deceleration|*dt^2/8``, about 0.1 mm at dt = 0.02 s); the reaction time must be
a multiple of ``dt`` so that the command changes at a step.

Two checks use it: without actuator lag the FMU's requirement equals the derived formula;
with the lag ``tau_a`` and a commanded reaction of ``t_react - tau_a``, the derived formula
is still sound (the guidance in docs/safe_distances.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pomsrl.monitor.safety.errors import SafeDistanceError


@dataclass(frozen=True)
class FmuManoeuvre:
    """Limits of one FMU run; ``t_command`` is when the follower's brake command starts.

    ``tau_a`` is the follower's actuator lag; the leader always brakes without lag.
    """

    t_command: float
    a_react: float
    b_follow: float
    b_lead: float
    tau_a: float


class VehiclePair:
    """Two instantiated Vehicle FMUs, reset between manoeuvres (no re-extraction)."""

    def __init__(self, path: Path) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        if not path.exists():
            raise SafeDistanceError(f"{path} does not exist; build it with `pomsrl fmus build`")
        description = read_model_description(str(path))
        self._vr = {v.name: v.valueReference for v in description.modelVariables}
        needed = {"a_cmd", "v0", "tau_a", "a_max", "a_accel_max", "x", "v"}
        missing = sorted(needed - set(self._vr))
        if missing:
            raise SafeDistanceError(f"{path} lacks the Vehicle variables {missing}")
        self._unzip = extract(str(path))
        self._cars = []
        for name in ("follower", "leader"):
            car = FMU2Slave(
                guid=description.guid,
                unzipDirectory=self._unzip,
                modelIdentifier=description.coSimulation.modelIdentifier,
                instanceName=name,
            )
            car.instantiate()
            self._cars.append(car)
        self._fresh = True

    def close(self) -> None:
        """Free both instances and the extracted files."""
        import shutil

        for car in self._cars:
            car.terminate()
            car.freeInstance()
        shutil.rmtree(self._unzip, ignore_errors=True)

    def max_gain(self, v_follow: float, v_lead: float, m: FmuManoeuvre, dt: float, horizon: float = 60.0) -> float:
        """Largest sampled ``x_follow - x_lead`` (metres gained by the follower) over the run."""
        follower, leader = self._cars
        vr = self._vr
        # The leader's worst case is braking at once: no lag on its side.
        for car, v0, b, tau in ((follower, v_follow, m.b_follow, m.tau_a), (leader, v_lead, m.b_lead, 0.0)):
            if not self._fresh:
                car.reset()
            car.setupExperiment(startTime=0.0)
            car.setReal([vr["v0"], vr["tau_a"], vr["a_max"], vr["a_accel_max"]], [v0, tau, b, max(m.a_react, 1e-9)])
            car.enterInitializationMode()
            car.exitInitializationMode()
        self._fresh = False
        command_step = round(m.t_command / dt)
        if abs(command_step * dt - m.t_command) > 1e-9:
            raise SafeDistanceError(f"t_command={m.t_command} is not a multiple of dt={dt}")
        gain, out = 0.0, [vr["x"], vr["v"]]
        leader.setReal([vr["a_cmd"]], [-m.b_lead])
        for k in range(int(round(horizon / dt))):
            follower.setReal([vr["a_cmd"]], [m.a_react if k < command_step else -m.b_follow])
            follower.doStep(k * dt, dt)
            leader.doStep(k * dt, dt)
            x_f, v_f = follower.getReal(out)
            x_l, v_l = leader.getReal(out)
            gain = max(gain, x_f - x_l)
            if k >= command_step + round(m.tau_a / dt) + 1 and v_f == 0 and v_l == 0:
                break
        return gain


def fmu_requirements(path: Path, speeds: np.ndarray, m: FmuManoeuvre, dt: float) -> np.ndarray:
    """Required gap (max gain, >= 0) on the grid ``speeds x speeds`` (follower, leader)."""
    pair = VehiclePair(path)
    try:
        return np.array([[pair.max_gain(float(u), float(w), m, dt) for w in speeds] for u in speeds])
    finally:
        pair.close()
