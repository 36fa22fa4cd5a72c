"""Wire-harness descriptions and their MuJoCo models.

A harness is a trunk cable with rigid connectors at both ends, optional branches (sub-cables leaving the
trunk, each ending in a connector) and clips (rigid tabs fixed on the cable that hook other cables).
Cables are chains of capsules with two hinge joints per link (bend only, which the physics study in
``shared/design/physics-study.md`` found 2x cheaper than ball joints at the same segment length); a cable with a
``torsional_stiffness`` GJ > 0 gets a third hinge per link about its own axis, so it twists. Joint stiffness
k = EI / segment length (GJ / segment length for twist) reproduces the cable's stiffness.

Each harness instance has a random *rest shape*: real harnesses come out of packaging with a permanent set
(kinks, arcs, coils), which is a large part of why they interlock in a bin. The rest shape is a smooth
random curvature profile in both bending planes, plus optionally the coil the trunk was shipped in (a ring);
their sizes are part of the frozen bin calibration (``docs/bin-calibration.md``).

Physical defaults and their sources are listed in ``docs/harness-model.md``.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from harnesspick.config_io import read_mapping, validate_mapping
from harnesspick.sim.collision_bits import HARNESS_CONAFFINITY, HARNESS_CONTYPE


class CableSpec(BaseModel):
    """A cable section's material: a bundle of insulated wires wrapped in tape or a sheath."""

    model_config = ConfigDict(extra="forbid")
    diameter: float = Field(0.008, gt=0.001, lt=0.05, description="outer diameter (m)")
    linear_density: float = Field(0.065, gt=0.0, lt=2.0, description="mass per length (kg/m)")
    bending_stiffness: float = Field(2e-3, gt=0.0, lt=1.0, description="EI (N m^2)")
    friction: float = Field(0.5, gt=0.0, le=2.0, description="Coulomb friction coefficient (PVC on PVC)")
    torsional_stiffness: float = Field(
        0.0, ge=0.0, lt=1.0,
        description="GJ (N m^2); 0: twist is not modelled (two bending hinges per link), > 0: a third hinge per link"
        " about the cable's axis with stiffness GJ / link length",
    )


class ConnectorSpec(BaseModel):
    """A rigid connector housing (box) at a cable end."""

    model_config = ConfigDict(extra="forbid")
    size: tuple[float, float, float] = Field((0.03, 0.02, 0.015), description="length, width, height (m)")
    mass: float = Field(0.015, gt=0.0, lt=1.0, description="kg")

    @model_validator(mode="after")
    def _positive(self) -> ConnectorSpec:
        if min(self.size) <= 0.0 or max(self.size) > 0.2:
            raise ValueError(f"connector size {self.size} must be in (0, 0.2] m")
        return self


class BranchSpec(BaseModel):
    """A sub-cable leaving the trunk at fraction ``at`` of its length, ending in a connector."""

    model_config = ConfigDict(extra="forbid")
    at: float = Field(..., gt=0.0, lt=1.0, description="position along the trunk (fraction)")
    length: float = Field(..., gt=0.02, lt=3.0, description="m")
    cable: CableSpec | None = None
    connector: ConnectorSpec = ConnectorSpec(size=(0.02, 0.012, 0.01), mass=0.005)


class ClipSpec(BaseModel):
    """A rigid clip (fir-tree or band clip) fixed on the trunk; its tab sticks out sideways.

    With ``head`` > 0 the tab ends in a crossbar of that length along the cable, the arrowhead of a fir-tree clip
    (the forked clips on the real harness in ``shared/data/real/depth/harness_bin_1.png``): a cable that slips
    between the head and the trunk is hooked.
    """

    model_config = ConfigDict(extra="forbid")
    at: float = Field(..., gt=0.0, lt=1.0, description="position along the trunk (fraction)")
    size: tuple[float, float, float] = Field((0.012, 0.016, 0.006), description="along cable, out, thick (m)")
    mass: float = Field(0.003, gt=0.0, lt=0.5, description="kg (tab and head together)")
    head: float = Field(0.0, ge=0.0, lt=0.1, description="length of the fir-tree head along the cable (m); 0: none")


class HarnessSpec(BaseModel):
    """A harness type: topology, dimensions and materials. Load user types with :func:`load_harness_spec`."""

    model_config = ConfigDict(extra="forbid")
    name: str
    length: float = Field(..., gt=0.05, lt=5.0, description="trunk length, connector to connector (m)")
    cable: CableSpec = CableSpec()
    connectors: tuple[ConnectorSpec, ConnectorSpec] = (ConnectorSpec(), ConnectorSpec())
    branches: list[BranchSpec] = []
    clips: list[ClipSpec] = []
    segment_length: float = Field(0.05, gt=0.005, lt=0.5, description="target capsule link length (m)")
    rest_curvature: float = Field(
        12.0, ge=0.0, lt=100.0, description="RMS curvature of the random rest shape (1/m); calibration"
    )
    tree_root: Literal["end", "middle"] = Field(
        "end",
        description="where each harness's kinematic tree is rooted: at connector A, or at the trunk's middle link (the"
        " same links and joints, half the tree depth: cheaper contact Jacobians, docs/simulation.md)",
    )
    coil_diameter: float = Field(
        0.0, ge=0.0, lt=5.0,
        description="diameter of the coil the trunk keeps from being shipped coiled (m), a permanent set added to the"
        " random rest shape; 0: none; calibration",
    )

    def trunk_links(self) -> int:
        return max(2, round(self.length / self.segment_length))

    def total_mass(self) -> float:
        """Nominal mass (kg): cables, connectors and clips."""
        m = self.length * self.cable.linear_density + sum(c.mass for c in self.connectors)
        for b in self.branches:
            m += b.length * (b.cable or self.cable).linear_density + b.connector.mass
        return m + sum(c.mass for c in self.clips)

    def digest(self) -> str:
        """A short hash of every field: equal for equal specs, different after any edit (cache keys, run settings)."""
        return hashlib.sha1(self.model_dump_json().encode()).hexdigest()[:12]


def load_harness_spec(path: str | Path) -> HarnessSpec:
    """Read a harness description from YAML or JSON; errors name the offending field."""
    raw = read_mapping(path, "harness")
    raw.setdefault("name", Path(path).stem)
    return validate_mapping(HarnessSpec, raw, "harness", path)


_PRESET_DIR = Path(__file__).resolve().parent.parent / "harness_presets"


def preset_names() -> list[str]:
    return sorted(p.stem for p in _PRESET_DIR.glob("*.yaml"))


def get_harness_spec(name_or_path: str | Path) -> HarnessSpec:
    """A preset by name (``medium``, ``long``) or a user file by path."""
    p = _PRESET_DIR / f"{name_or_path}.yaml"
    if p.exists():
        return load_harness_spec(p)
    if Path(name_or_path).exists():
        return load_harness_spec(name_or_path)
    if Path(name_or_path).suffix.lower() in (".yaml", ".yml", ".json") or "/" in str(name_or_path):
        raise ValueError(f"harness file not found: {name_or_path}")
    raise ValueError(f"unknown harness type {name_or_path!r}: presets are {preset_names()}, or give a file path")


# ----------------------------------------------------------------------------------------------------------
# Model building


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _axis_quat(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), angle)
    return q


def _smooth_profile(rng: np.random.Generator, n: int, rms: float, corr_links: float) -> np.ndarray:
    """A smooth random sequence of length n with the given RMS and correlation length (in links)."""
    if rms == 0.0 or n == 0:
        return np.zeros(n)
    white = rng.standard_normal(n + 8)
    k = max(1.0, corr_links)
    t = np.arange(-3 * int(math.ceil(k)), 3 * int(math.ceil(k)) + 1)
    kern = np.exp(-0.5 * (t / k) ** 2)
    sm = np.convolve(white, kern, mode="same")[4 : 4 + n]
    sm = sm / (np.sqrt(np.mean(sm**2)) + 1e-12)
    return rms * sm


class _ChainBuilder:
    """Adds capsule chains to an MjSpec body tree."""

    def __init__(self, prefix: str, rng: np.random.Generator, spec: HarnessSpec):
        self.prefix = prefix
        self.rng = rng
        self.spec = spec
        self.n_links = 0

    @staticmethod
    def _joint_params(k: float) -> dict:
        """A cable hinge of stiffness ``k`` (N m / rad)."""
        return {
            "stiffness": k,
            # Damping 5 ms x stiffness and armature 2e-6 kg m^2: stable at dt 2-4 ms (physics study, sec. 6).
            "damping": 0.005 * k,
            "armature": 2e-6,
        }

    def chain(
        self,
        parent: mujoco.MjsBody,
        pos: np.ndarray,
        quat: np.ndarray,
        length: float,
        cable: CableSpec,
        tag: str,
        first_jointed: bool,
        coil: float = 0.0,
        bend_first: bool = False,
    ) -> list[mujoco.MjsBody]:
        """A chain of capsules starting at ``pos`` in ``parent``, heading along the local +x of ``quat``.

        With ``coil`` (+1 or -1, the sense) the rest shape also carries the spec's coil: a constant curvature
        2 / ``coil_diameter`` in the first bending plane (a flat ring when there is no random part; the random part
        lifts it out of plane). ``bend_first`` gives the first link its rest bend too (a chain continuing another).
        """
        n = max(2, round(length / self.spec.segment_length))
        seg = length / n
        r = cable.diameter / 2
        mass = cable.linear_density * seg
        bend = self._joint_params(cable.bending_stiffness / seg)
        hinges = [((0, 1, 0), "y", bend), ((0, 0, 1), "z", bend)]
        if cable.torsional_stiffness > 0:  # twist about the link's own axis
            hinges.append(((1, 0, 0), "x", self._joint_params(cable.torsional_stiffness / seg)))
        corr = max(1.5, 0.12 / seg)  # curvature correlation length about 12 cm
        kappa_y = _smooth_profile(self.rng, n, self.spec.rest_curvature, corr)
        kappa_z = _smooth_profile(self.rng, n, self.spec.rest_curvature, corr)
        if coil and self.spec.coil_diameter > 0:
            kappa_y = kappa_y + coil * 2.0 / self.spec.coil_diameter
        def rest_bend(i: int) -> np.ndarray:  # link i's rest rotation relative to link i-1
            return _quat_mul(_axis_quat((0, 1, 0), kappa_y[i] * seg), _axis_quat((0, 0, 1), kappa_z[i] * seg))

        bodies = []
        body = parent
        for i in range(n):
            if i == 0:
                p, q = pos, (_quat_mul(quat, rest_bend(0)) if bend_first else quat)
            else:
                p, q = np.array([seg, 0.0, 0.0]), rest_bend(i)
            body = body.add_body(name=f"{self.prefix}{tag}{i}", pos=p, quat=q)
            if i > 0 or first_jointed:
                for ax, an, params in hinges:
                    body.add_joint(
                        name=f"{self.prefix}{tag}{i}_{an}",
                        type=mujoco.mjtJoint.mjJNT_HINGE,
                        axis=ax,
                        limited=0,
                        **params,
                    )
            body.add_geom(
                name=f"{self.prefix}{tag}{i}_g",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0, 0, 0, seg, 0, 0],
                size=[r, 0, 0],
                mass=mass,
                friction=[cable.friction, 0.005, 0.0001],
                contype=HARNESS_CONTYPE,
                conaffinity=HARNESS_CONAFFINITY,
                rgba=[0.15, 0.15, 0.17, 1],
            )
            bodies.append(body)
            self.n_links += 1
        return bodies

    def connector(self, body: mujoco.MjsBody, at_x: float, conn: ConnectorSpec, name: str, sign: float) -> None:
        lx, wy, hz = conn.size
        body.add_geom(
            name=f"{self.prefix}{name}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[at_x + sign * lx / 2, 0, 0],
            size=[lx / 2, wy / 2, hz / 2],
            mass=conn.mass,
            friction=[self.spec.cable.friction, 0.005, 0.0001],
            contype=HARNESS_CONTYPE,
            conaffinity=HARNESS_CONAFFINITY,
            rgba=[0.85, 0.85, 0.8, 1],
        )


def add_harness(
    parent: mujoco.MjsBody,
    spec: HarnessSpec,
    index: int,
    rng: np.random.Generator,
    pos: np.ndarray,
    quat: np.ndarray,
) -> str:
    """Add one harness with a free root under ``parent``; returns its name prefix (``h{index}_``).

    Bodies are named ``h{i}_t{k}`` (trunk), ``h{i}_b{j}_{k}`` (branches); geoms ``..._g``; connectors
    ``h{i}_connA``, ``h{i}_connB``, ``h{i}_b{j}_conn``; clips ``h{i}_clip{j}``.
    """
    prefix = f"h{index}_"
    cb = _ChainBuilder(prefix, rng, spec)
    root = parent.add_body(name=f"{prefix}root", pos=pos, quat=quat)
    root.add_freejoint(name=f"{prefix}free")
    n = spec.trunk_links()
    seg = spec.length / n
    identity = np.array([1.0, 0, 0, 0])
    if spec.tree_root == "end":
        # The root body carries no geometry; its first child is the first trunk link, welded to it.
        trunk = cb.chain(root, np.zeros(3), identity, spec.length, spec.cable, "t", first_jointed=False, coil=1.0)
        cb.connector(trunk[0], 0.0, spec.connectors[0], "connA", -1.0)
    else:
        # Rooted at the middle link: links mid..n-1 head toward connector B as above; links mid-1..0 hang from link
        # mid's A-side end, turned by pi about z so they head toward connector A. Same links, hinges and geoms;
        # a backward link's origin is its end nearer the middle.
        mid = n // 2
        fwd = cb.chain(root, np.zeros(3), identity, (n - mid) * seg, spec.cable, "f", first_jointed=False, coil=1.0)
        bwd = cb.chain(fwd[0], np.zeros(3), _axis_quat((0, 0, 1), np.pi), mid * seg, spec.cable, "r",
                       first_jointed=True, coil=1.0, bend_first=True)
        trunk = list(reversed(bwd)) + fwd
        for k, b in enumerate(trunk):  # trunk names run from connector A (t0) to B, whatever the tree
            old = b.name
            for el in (*b.joints, *b.geoms):
                el.name = el.name.replace(old, f"{prefix}t{k}")
            b.name = f"{prefix}t{k}"
        cb.connector(trunk[0], seg, spec.connectors[0], "connA", +1.0)
    cb.connector(trunk[-1], seg, spec.connectors[1], "connB", +1.0)
    for j, clip in enumerate(spec.clips):
        k = min(n - 1, int(clip.at * n))
        lx, out, th = clip.size
        ang = rng.uniform(0, 2 * np.pi)
        off = spec.cable.diameter / 2 + out / 2
        radial = np.array([0.0, math.cos(ang), math.sin(ang)])
        parts = [(f"{prefix}clip{j}", off, [lx / 2, out / 2, th / 2])]
        if clip.head > 0:  # crossbar at the tab's tip, as thick as the tab
            parts.append((f"{prefix}clip{j}_head", off + out / 2 + th / 2, [clip.head / 2, th / 2, th / 2]))
        for name, r, size in parts:
            trunk[k].add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=np.array([seg / 2, 0.0, 0.0]) + r * radial,
                quat=_axis_quat((1, 0, 0), ang),
                size=size,
                mass=clip.mass / len(parts),
                friction=[spec.cable.friction, 0.005, 0.0001],
                contype=HARNESS_CONTYPE,
                conaffinity=HARNESS_CONAFFINITY,
                rgba=[0.9, 0.55, 0.1, 1],
            )
    for j, br in enumerate(spec.branches):
        k = min(n - 1, max(0, int(br.at * n)))
        side = rng.choice([-1.0, 1.0])
        yaw = side * rng.uniform(np.pi / 4, np.pi / 2)
        cable = br.cable or spec.cable
        bodies = cb.chain(
            trunk[k], np.array([seg / 2, 0, 0]), _axis_quat((0, 0, 1), yaw), br.length, cable, f"b{j}_", True
        )
        bseg = br.length / len(bodies)
        cb.connector(bodies[-1], bseg, br.connector, f"b{j}_conn", +1.0)
    return prefix


def harness_body_ids(model: mujoco.MjModel, index: int) -> np.ndarray:
    """Body ids of harness ``index`` (its root and every link)."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"h{index}_root")
    if root < 0:
        raise KeyError(f"no harness {index} in the model")
    return np.flatnonzero(model.body_rootid == root)


def measured_mass(model: mujoco.MjModel, index: int) -> float:
    """Total mass of harness ``index`` in the compiled model (kg)."""
    return float(model.body_mass[harness_body_ids(model, index)].sum())


def trunk_length(model: mujoco.MjModel, data: mujoco.MjData, index: int) -> float:
    """Arc length of the trunk's capsule centre line, connector A to connector B (m), gaps between links included."""
    caps = []
    for k in range(len(_trunk_ids(model, index))):
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"h{index}_t{k}_g")
        half_axis = float(model.geom_size[g, 1]) * data.geom_xmat[g].reshape(3, 3)[:, 2]
        caps.append((data.geom_xpos[g] - half_axis, data.geom_xpos[g] + half_axis))
    # Walk A to B: start at t0's end away from t1, then each capsule's end away from the point reached.
    start = max(caps[0], key=lambda e: np.linalg.norm(e - caps[1][0]) + np.linalg.norm(e - caps[1][1]))
    pts = [start]
    for e0, e1 in caps:
        pts.append(max((e0, e1), key=lambda e: np.linalg.norm(e - pts[-1])))
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _trunk_ids(model: mujoco.MjModel, index: int) -> list[int]:
    ids: list[int] = []
    k = 0
    while True:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"h{index}_t{k}")
        if b < 0:
            return ids
        ids.append(b)
        k += 1
