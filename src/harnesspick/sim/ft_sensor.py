"""Simulated 6-axis wrist force/torque sensor (the original cell's DynPick WEF-6A200 on the right wrist).

Sampling: a :meth:`Simulation.add_hook` reads MuJoCo's ``force``/``torque`` site sensors (``rwrist_force``,
``rwrist_torque`` on site ``rwrist_ft`` at the right flange) at ``sample_rate_hz`` (default 20 Hz like the
original driver's 50 ms poll; up to the physics rate, 500 Hz at dt 2 ms: a hook fires at most once per step).

Sign convention (as the DynPick, "+Fz = pulling load"): axes are the sensor site's axes, z along the approach
(tool) direction, y along the jaw closing axis, x = y × z. The reported wrench is the one the hand (and whatever it
holds) exerts **on the sensor**, torque about the site origin (the flange centre). So with the tool pointing
straight down a hanging load of mass m reads Fz = +m g after tare. MuJoCo's sensors report the opposite
(the force the parent side applies to the child body), so both are negated.

Noise: additive zero-mean Gaussian, independent per axis and sample, from a seeded generator, then (optionally)
quantised to the DynPick's count resolution (1/32.765 N, 1/1638.25 N m). Default std, computed here from the
real recordings ``shared/data/real/force``: ``zero.txt`` holds 4 identical rows (the stored column means), so its
std is exactly 0 and says nothing about noise. The std was therefore taken from the first 0.8 s (16 samples at
20 Hz) of the 12 ``raw_20230425*`` traces, the phase before the lift loads the sensor, each window detrended by a
line (the arm starts moving) and pooled: Fx 0.152, Fy 0.125, Fz 0.112 N; Mx 0.0088, My 0.0073, Mz 0.0081 N m
(about 4-5 counts for forces, 12-14 counts for torques). It includes any vibration of the moving arm, so it is
an upper bound on the electrical noise.

Tare: the mean of the un-tared samples of the last ``tare_window`` seconds (default 1 s, like the original loop's
~18-sample, 1 s ``F0_reset``); if there are none yet, one sample taken now. Samples keep the offset in force when
they were taken, except the newest, which a tare re-zeroes (it is what ``latest()`` returns until the next sample).
"""

from __future__ import annotations

from collections import deque
from typing import cast

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harnesspick.devices.gravity import HandLoad
from harnesspick.devices.interfaces import WrenchSample
from harnesspick.sim.engine import Simulation
from harnesspick.sim.robot_model import FT_FORCE_SENSOR, FT_TORQUE_SENSOR

DYNPICK_COUNTS_PER_N = 32.765
DYNPICK_COUNTS_PER_NM = 1638.25


class FTSensorConfig(BaseModel):
    """Parameters of the simulated wrist sensor (sources in the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sample_rate_hz: float = Field(20.0, gt=0, description="Sample rate (Hz). Original cell: 20 Hz.")
    force_noise_std: tuple[float, float, float] = Field(
        (0.152, 0.125, 0.112), description="Per-axis force noise std (N), from the real traces."
    )
    torque_noise_std: tuple[float, float, float] = Field(
        (0.0088, 0.0073, 0.0081), description="Per-axis torque noise std (N m), from the real traces."
    )
    quantize: bool = Field(True, description="Round to the DynPick's count resolution.")
    seed: int = Field(0, description="Seed of the noise generator.")
    buffer_seconds: float = Field(120.0, gt=0, description="History kept for read_since (s).")
    tare_window: float = Field(1.0, gt=0, description="Tare averages the samples of this many last seconds.")


class SimForceTorqueSensor:
    """Implements :class:`harnesspick.devices.interfaces.ForceTorqueSensor` on a MuJoCo force/torque pair."""

    def __init__(
        self,
        sim: Simulation,
        cfg: FTSensorConfig | None = None,
        force_sensor: str = FT_FORCE_SENSOR,
        torque_sensor: str = FT_TORQUE_SENSOR,
    ):
        self.sim = sim
        self.cfg = cfg = cfg or FTSensorConfig()
        m = sim.model
        rate = cfg.sample_rate_hz
        if rate * sim.timestep > 1.0 + 1e-9:
            raise ValueError(f"sample rate {rate} Hz exceeds the physics rate {1 / sim.timestep:.0f} Hz")
        self.sample_rate_hz = float(rate)
        fs, ts = m.sensor(force_sensor), m.sensor(torque_sensor)
        types = (m.sensor_type[fs.id], m.sensor_type[ts.id])
        if types != (mujoco.mjtSensor.mjSENS_FORCE, mujoco.mjtSensor.mjSENS_TORQUE):
            raise ValueError(f"{force_sensor}/{torque_sensor} must be MuJoCo force/torque sensors")
        self._fadr = int(m.sensor_adr[fs.id])
        self._tadr = int(m.sensor_adr[ts.id])
        self._rng = np.random.default_rng(cfg.seed)
        self._std = np.array([*cfg.force_noise_std, *cfg.torque_noise_std], dtype=float)
        self._res = np.array([1 / DYNPICK_COUNTS_PER_N] * 3 + [1 / DYNPICK_COUNTS_PER_NM] * 3)
        n = max(1, int(np.ceil(cfg.buffer_seconds * rate)))
        self._t: deque[float] = deque(maxlen=n)
        self._raw: deque[np.ndarray] = deque(maxlen=n)  # noisy, un-tared
        self._out: deque[WrenchSample] = deque(maxlen=n)  # tared, as reported
        self.bias = np.zeros(6)
        self._site = int(m.sensor_objid[fs.id])
        self._waist = m.body("WAIST").id if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "WAIST") >= 0 else 0
        sim.add_hook(1.0 / rate, self._sample)

    def true_wrench(self) -> np.ndarray:
        """The noiseless, un-tared wrench (Fx, Fy, Fz, Mx, My, Mz) in the documented convention, now."""
        sd = self.sim.data.sensordata
        return -np.concatenate([sd[self._fadr : self._fadr + 3], sd[self._tadr : self._tadr + 3]])

    def _measure(self) -> np.ndarray:
        w = self.true_wrench() + self._std * self._rng.standard_normal(6)
        if self.cfg.quantize:
            w = np.round(w / self._res) * self._res
        return w

    def _sample(self) -> None:
        raw = self._measure()
        t = self.sim.time
        self._t.append(t)
        self._raw.append(raw)
        w = raw - self.bias
        self._out.append(WrenchSample(t, w[:3].copy(), w[3:].copy(), rotation=self.rotation()))

    def hand_load(self) -> HandLoad:
        """Mass and centre of mass (sensor frame) of everything below the sensor, from the model (what
        :func:`harnesspick.devices.gravity.identify_hand_load` estimates on a real cell)."""
        m, d = self.sim.model, self.sim.data
        body = int(m.site_bodyid[self._site])
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        r = d.site_xmat[self._site].reshape(3, 3)
        com = r.T @ (d.subtree_com[body] - d.site_xpos[self._site])
        return HandLoad(
            float(m.body_subtreemass[body]), cast("tuple[float, float, float]", tuple(float(x) for x in com))
        )

    def rotation(self) -> np.ndarray:
        """The sensor frame's orientation in the robot base frame (WAIST) now."""
        d = self.sim.data
        return d.xmat[self._waist].reshape(3, 3).T @ d.site_xmat[self._site].reshape(3, 3)

    def tare(self) -> None:
        """Zero the sensor: offset = mean of the last ``tare_window`` s of samples (or one sample now)."""
        t_end = self.sim.time
        raws = [r for t, r in zip(self._t, self._raw, strict=True) if t >= t_end - self.cfg.tare_window - 1e-9]
        if not raws:
            raws = [self._measure()]
        self.bias = np.mean(raws, axis=0)
        if self._out:  # the newest sample is what latest() returns until the next one: re-zero it too
            last, w = self._out[-1], self._raw[-1] - self.bias
            self._out[-1] = WrenchSample(last.t, w[:3].copy(), w[3:].copy(), rotation=last.rotation)

    def latest(self) -> WrenchSample:
        """The newest sample (one is taken now if none exists yet)."""
        if not self._out:
            self._sample()
        return self._out[-1]

    def read_since(self, t: float) -> list[WrenchSample]:
        """All buffered samples with time >= t, oldest first."""
        out = []
        for s in reversed(self._out):
            if s.t < t:
                break
            out.append(s)
        out.reverse()
        return out

    def mean_since(self, t: float) -> WrenchSample:
        """Mean of the samples since t (convenience for tests and averaging policies)."""
        samples = self.read_since(t) or [self.latest()]
        f = np.mean([s.force for s in samples], axis=0)
        tq = np.mean([s.torque for s in samples], axis=0)
        return WrenchSample(samples[-1].t, f, tq)
