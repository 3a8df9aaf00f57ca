"""The tuned-config schema: every parameter the real-time kernels need, with units.

A tuned config is a JSON object (``tuning/configs/*.json`` are written in it, ``jaxtele export
--config`` reads it). Schema version :data:`SCHEMA_VERSION` = 1::

    {
      "schema_version": 1,
      "name": "default",                        # free text label
      "robot": {"avateering": "darwin", "handover": "lwr4"},
      "avateering": {
        "technique": "FREE" | "NO_DOF" | "NO_DOF_JIT" | "ONE_DOF" | "TWO_DOF",
        "sensor_rate_hz": 30,                   # skeleton rate (Kinect: 30 Hz)
        "servo_rate_hz": 125,                   # Darwin-OP CM-730 servo loop (8 ms)
        "q_rest_rad": [[θ1, θ3, θ5], [θ1, θ3, θ5]],   # right, left arm rest pose
        "scene": {"plank_center_m": [x, y, z], "plank_yaw_rad": 0, "plank_size_m": [16, 11.6, 2.4] cm},
        "agent_params": {NAME: VALUE, ...}      # jaxtele.arbitration.AgentParams fields; the unit
                                                # is in the name's suffix (_m, _s, _1_s, _rad_s...)
      },
      "handover": {
        "control_rate_hz": 100,                 # FRI cycle of seed 2 §III-B
        "dmp": {"n_bases": 20, "K": 100, "D": 20, "alpha": 4, "tau": 1.0,
                "mu": 0.5, "sigma": 0.1, "Kv": 10.0, "shape_gain": 1.0,   # mu, sigma: nominal s
                "weights": [[w_x, w_y, w_z] * n_bases]},   # seed 2 eqs. (4)-(7), jaxtele.dmp
        "K_pos": 5.0, "K_rot": 2.0,             # drift gains of eqs. (8)-(9), 1/s
        "goal_offset_m": [0, 0, 0.08],          # delivery point relative to the hand
        "delivery_quat_wxyz": [w, x, y, z],     # per-object delivery orientation (world)
        "orient_start": 0.6,                    # (unused by jaxtele.dmp's orientation window)
        "q_rest_rad": [7], "q_storage_rad": [7],
        "limits": {"vel_rad_s": [7], "acc_rad_s2": [7], "jerk_rad_s3": [7]}
      },
      "watchdog": {"source_timeout_s": 0.5, "stale_s": 0.25,
                   "max_hand_speed_m_s": 4.0, "workspace_radius_m": 3.0},
      "provenance": {...}                       # free-form: who fitted it, on what data
    }

A value may be a bare number/list (then it is in the documented unit, see :data:`UNITS`) or
``{"value": ..., "unit": "..."}`` where the unit must equal the documented one (no conversions:
a wrong unit is an error, not a guess). :func:`default_config` writes the ``{"value", "unit"}``
form. :func:`validate_config` returns the normalised config (bare values, missing optional
keys filled from the defaults) or raises :class:`~jaxtele.errors.ConfigError` with one message
naming the offending key.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from jaxtele.errors import BundleError, ConfigError

SCHEMA_VERSION = 1
TECHNIQUES = ("FREE", "NO_DOF", "NO_DOF_JIT", "ONE_DOF", "TWO_DOF")

#: unit of every documented leaf (dotted path); agent params not listed here are unit "1"
#: unless the arbitration module documents otherwise.
UNITS: dict[str, str] = {
    "avateering.sensor_rate_hz": "Hz",
    "avateering.servo_rate_hz": "Hz",
    "avateering.q_rest_rad": "rad",
    "avateering.scene.plank_center_m": "m",
    "avateering.scene.plank_yaw_rad": "rad",
    "avateering.scene.plank_size_m": "m",
    "handover.control_rate_hz": "Hz",
    "handover.dmp.n_bases": "1",
    "handover.dmp.K": "1/s^2",
    "handover.dmp.D": "1/s",
    "handover.dmp.alpha": "1",
    "handover.dmp.tau": "s",
    "handover.dmp.mu": "s",
    "handover.dmp.sigma": "s",
    "handover.dmp.Kv": "1",
    "handover.dmp.shape_gain": "1",
    "handover.dmp.weights": "m",
    "handover.K_pos": "1/s",
    "handover.K_rot": "1/s",
    "handover.goal_offset_m": "m",
    "handover.delivery_quat_wxyz": "1",
    "handover.orient_start": "1",
    "handover.q_rest_rad": "rad",
    "handover.q_storage_rad": "rad",
    "handover.limits.vel_rad_s": "rad/s",
    "handover.limits.acc_rad_s2": "rad/s^2",
    "handover.limits.jerk_rad_s3": "rad/s^3",
    "watchdog.source_timeout_s": "s",
    "watchdog.stale_s": "s",
    "watchdog.max_hand_speed_m_s": "m/s",
    "watchdog.workspace_radius_m": "m",
}

# Units of agent parameters from their name suffix (jaxtele.arbitration puts units in the names:
# ``field_growth_1_s`` is 1/s, ``turn_max_rad_s`` rad/s, ``walk_gain_m_s_rad`` m/s/rad, ...).
_AGENT_UNIT_SUFFIXES = (("_m_s_rad", "m/s/rad"), ("_rad_s", "rad/s"), ("_m_s", "m/s"),
                        ("_1_s", "1/s"), ("_deg", "deg"), ("_rad", "rad"), ("_hz", "Hz"),
                        ("_m", "m"), ("_s", "s"))

_N_LWR = 7
#: LWR4+ velocity limits (rad/s): 110/110/128/128/204/184/184 deg/s (DESIGN.md).
_LWR_VEL = [math.radians(v) for v in (110, 110, 128, 128, 204, 184, 184)]
#: acceleration / jerk limits for the jerk-limited interpolator. Not given by seed 2 (KRC-side
#: limits); chosen so that a 1 s human-speed reach stays unclipped and documented as assumptions.
_LWR_ACC = [8.0, 8.0, 10.0, 10.0, 15.0, 15.0, 15.0]
_LWR_JERK = [80.0, 80.0, 100.0, 100.0, 150.0, 150.0, 150.0]


def _agent_defaults() -> dict[str, Any]:
    """AgentParams defaults as plain JSON numbers/lists (from jaxtele.arbitration when built)."""
    try:
        from jaxtele.arbitration import default_agent_params
    except ImportError:
        return {"blend": 0.0}  # minimal placeholder until jaxtele.arbitration lands
    p = default_agent_params()
    fields = p._asdict() if hasattr(p, "_asdict") else dict(vars(p))
    return {k: np.asarray(v).tolist() for k, v in fields.items()}


def _agent_unit(name: str) -> str:
    try:
        from jaxtele.arbitration import AGENT_PARAM_UNITS  # optional table
        if name in AGENT_PARAM_UNITS:
            return str(AGENT_PARAM_UNITS[name])
    except ImportError:
        pass
    for suffix, unit in _AGENT_UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "1"


def _dmp_defaults() -> dict[str, Any]:
    """jaxtele.dmp's defaults (K=100, D=2 sqrt K, alpha=4, tau=1 s, mu=0.5, sigma=0.1 nominal s,
    Kv = tau sqrt K) with a gentle lift-then-reach shape in the weights."""
    n_bases = 20
    from jaxtele.dmp import handover as h

    K, tau = h.DEFAULT_K, h.DEFAULT_TAU
    c = np.linspace(0.0, 1.0, n_bases)
    w = np.zeros((n_bases, 3))
    w[:, 2] = 0.05 * np.sin(np.pi * c)
    return {"n_bases": n_bases, "K": K, "D": round(2.0 * math.sqrt(K), 9), "alpha": h.DEFAULT_ALPHA,
            "tau": tau, "mu": h.DEFAULT_MU, "sigma": h.DEFAULT_SIGMA,
            "Kv": round(tau * math.sqrt(K), 9), "shape_gain": 1.0, "weights": w.round(6).tolist()}


def default_config() -> dict[str, Any]:
    """The embedded default tuned config (schema 1), values in ``{"value", "unit"}`` form.

    Built from the other modules' defaults where they exist (``jaxtele.arbitration``'s
    ``default_agent_params``); the handover numbers are the seed-2 settings (100 Hz control,
    LWR4+ velocity limits) and documented assumptions for the DMP gains.
    """
    raw = {
        "schema_version": SCHEMA_VERSION,
        "name": "default",
        "robot": {"avateering": "darwin", "handover": "lwr4"},
        "avateering": {
            "technique": "TWO_DOF",
            "sensor_rate_hz": 30.0,
            "servo_rate_hz": 125.0,
            "q_rest_rad": [[0.0, 0.15, 0.3], [0.0, 0.15, 0.3]],
            # the plank of the study on its crate (sim/scenes.py PlankLayout: centre
            # (0.16, 0, -0.11) m in the torso frame, 16 x 11.6 x 2.4 cm)
            "scene": {"plank_center_m": [0.16, 0.0, -0.11], "plank_yaw_rad": 0.0,
                      "plank_size_m": [0.16, 0.116, 0.024]},
            "agent_params": _agent_defaults(),
        },
        "handover": {
            "control_rate_hz": 100.0,
            "dmp": _dmp_defaults(),
            "K_pos": 5.0,
            "K_rot": 2.0,
            "goal_offset_m": [0.0, 0.0, 0.08],
            "delivery_quat_wxyz": [0.0, 1.0, 0.0, 0.0],
            "orient_start": 0.6,
            "q_rest_rad": [0.0, -0.5, 0.0, 1.4, 0.0, -0.9, 0.0],
            "q_storage_rad": [1.2, -0.6, 0.0, 1.2, 0.0, -1.0, 0.0],
            "limits": {"vel_rad_s": [round(v, 9) for v in _LWR_VEL], "acc_rad_s2": _LWR_ACC,
                       "jerk_rad_s3": _LWR_JERK},
        },
        "watchdog": {"source_timeout_s": 0.5, "stale_s": 0.25, "max_hand_speed_m_s": 4.0,
                     "workspace_radius_m": 3.0},
        "provenance": {"source": "jaxtele embedded defaults (untuned)"},
    }
    return _with_units(raw)


def _with_units(cfg: dict) -> dict:
    out = copy.deepcopy(cfg)

    def wrap(d: dict, prefix: str):
        for k, v in list(d.items()):
            path = f"{prefix}.{k}" if prefix else k
            if path in UNITS:
                d[k] = {"value": v, "unit": UNITS[path]}
            elif prefix == "avateering.agent_params":
                d[k] = {"value": v, "unit": _agent_unit(k)}
            elif isinstance(v, dict) and path not in ("provenance", "robot"):
                wrap(v, path)

    wrap(out, "")
    return out


# ----------------------------------------------------------------------------- validation
def _fail(path: str, msg: str):
    raise ConfigError(f"config key {path!r}: {msg}")


def _unwrap(path: str, v, unit: str):
    if isinstance(v, dict):
        if set(v) - {"value", "unit"} or "value" not in v:
            _fail(path, f"expected a number/list or {{'value', 'unit'}}, got keys {sorted(v)}")
        if "unit" in v and v["unit"] != unit:
            _fail(path, f"unit {v['unit']!r} given, the schema's unit is {unit!r} (no conversion)")
        return v["value"]
    return v


def _num(path, v, unit, *, lo=None, hi=None, strict_lo=False, integer=False, shape=None):
    v = _unwrap(path, v, unit)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        _fail(path, f"expected numbers, got {v!r:.60}")
    if a.dtype == object:
        _fail(path, "ragged list")
    if shape is not None and tuple(a.shape) != tuple(shape):
        _fail(path, f"expected shape {tuple(shape)}, got {tuple(a.shape)}")
    if not np.all(np.isfinite(a)):
        _fail(path, "contains NaN or infinity")
    if lo is not None and (np.any(a <= lo) if strict_lo else np.any(a < lo)):
        _fail(path, f"must be {'>' if strict_lo else '>='} {lo}, got {a.tolist()}")
    if hi is not None and np.any(a > hi):
        _fail(path, f"must be <= {hi}, got {a.tolist()}")
    if integer:
        if a.shape != () or a != round(float(a)):
            _fail(path, f"expected an integer, got {v!r}")
        return int(a)
    return float(a) if a.shape == () else a.tolist()


def _section(cfg, path, required=True) -> dict:
    cur = cfg
    for part in path.split("."):
        if not isinstance(cur, dict) or part not in cur:
            if required:
                raise ConfigError(f"config: missing section {path!r}")
            return {}
        cur = cur[part]
    if not isinstance(cur, dict):
        raise ConfigError(f"config key {path!r}: expected an object, got {type(cur).__name__}")
    return cur


def _check_keys(d: dict, path: str, allowed: set[str]):
    extra = sorted(set(d) - allowed)
    if extra:
        raise ConfigError(f"config section {path!r}: unknown key {extra[0]!r} "
                          f"(allowed: {sorted(allowed)})")


def validate_config(cfg: Any) -> dict[str, Any]:
    """Validate a tuned config and return it normalised (bare values, defaults filled).

    Raises :class:`ConfigError` naming the first offending key; a config of another schema
    version raises :class:`BundleError` (it cannot be read by this jaxtele).

    >>> c = validate_config(default_config())
    >>> c["handover"]["control_rate_hz"], c["avateering"]["technique"]
    (100.0, 'TWO_DOF')
    """
    if not isinstance(cfg, dict):
        raise ConfigError(f"config: expected a JSON object, got {type(cfg).__name__}")
    if "schema_version" not in cfg:
        raise ConfigError("config: missing 'schema_version'")
    if cfg["schema_version"] != SCHEMA_VERSION:
        raise BundleError(f"config schema_version {cfg['schema_version']!r} is not supported "
                          f"(this jaxtele reads schema {SCHEMA_VERSION})")
    d = _with_units_stripped(default_config())
    _check_keys(cfg, "", {"schema_version", "name", "robot", "avateering", "handover",
                          "watchdog", "provenance"})
    out: dict[str, Any] = {"schema_version": SCHEMA_VERSION, "name": str(cfg.get("name", "unnamed"))}

    robot = cfg.get("robot", d["robot"])
    if not isinstance(robot, dict):
        _fail("robot", "expected an object")
    _check_keys(robot, "robot", {"avateering", "handover"})
    if robot.get("avateering", "darwin") != "darwin":
        _fail("robot.avateering", f"only 'darwin' is supported, got {robot['avateering']!r}")
    if robot.get("handover", "lwr4") != "lwr4":
        _fail("robot.handover", f"only 'lwr4' is supported, got {robot['handover']!r}")
    out["robot"] = {"avateering": "darwin", "handover": "lwr4"}

    # --- avateering
    av = _section(cfg, "avateering")
    _check_keys(av, "avateering", {"technique", "sensor_rate_hz", "servo_rate_hz", "q_rest_rad",
                                   "scene", "agent_params"})
    tech = _unwrap("avateering.technique", av.get("technique", "FREE"), "1")
    if tech not in TECHNIQUES:
        _fail("avateering.technique", f"unknown technique {tech!r}; known: {list(TECHNIQUES)}")
    a_out: dict[str, Any] = {"technique": tech}
    for k in ("sensor_rate_hz", "servo_rate_hz"):
        a_out[k] = _num(f"avateering.{k}", av.get(k, d["avateering"][k]), "Hz", lo=1.0, hi=2000.0)
    if a_out["servo_rate_hz"] < a_out["sensor_rate_hz"]:
        _fail("avateering.servo_rate_hz", "must be >= sensor_rate_hz (interpolation up-samples)")
    a_out["q_rest_rad"] = _num("avateering.q_rest_rad", av.get("q_rest_rad", d["avateering"]["q_rest_rad"]),
                               "rad", shape=(2, 3))
    sc = av.get("scene", {})
    if not isinstance(sc, dict):
        _fail("avateering.scene", "expected an object")
    sd = d["avateering"]["scene"]
    _check_keys(sc, "avateering.scene", set(sd))
    a_out["scene"] = {
        "plank_center_m": _num("avateering.scene.plank_center_m", sc.get("plank_center_m", sd["plank_center_m"]),
                               "m", shape=(3,)),
        "plank_yaw_rad": _num("avateering.scene.plank_yaw_rad", sc.get("plank_yaw_rad", sd["plank_yaw_rad"]), "rad"),
        "plank_size_m": _num("avateering.scene.plank_size_m", sc.get("plank_size_m", sd["plank_size_m"]),
                             "m", lo=0.0, strict_lo=True, shape=(3,)),
    }
    ap_def = d["avateering"]["agent_params"]
    ap = av.get("agent_params", {})
    if not isinstance(ap, dict):
        _fail("avateering.agent_params", "expected an object")
    _check_keys(ap, "avateering.agent_params", set(ap_def))
    a_out["agent_params"] = {}
    for k, dv in ap_def.items():
        shape = np.shape(dv)
        a_out["agent_params"][k] = _num(f"avateering.agent_params.{k}", ap.get(k, dv),
                                        _agent_unit(k), shape=shape)
    out["avateering"] = a_out

    # --- handover
    ho = _section(cfg, "handover")
    hd = d["handover"]
    _check_keys(ho, "handover", set(hd))
    h_out: dict[str, Any] = {}
    h_out["control_rate_hz"] = _num("handover.control_rate_hz", ho.get("control_rate_hz", hd["control_rate_hz"]),
                                    "Hz", lo=1.0, hi=5000.0)
    dm = ho.get("dmp", {})
    if not isinstance(dm, dict):
        _fail("handover.dmp", "expected an object")
    _check_keys(dm, "handover.dmp", set(hd["dmp"]))
    dmo: dict[str, Any] = {}
    dmo["n_bases"] = _num("handover.dmp.n_bases", dm.get("n_bases", hd["dmp"]["n_bases"]), "1",
                          lo=1, hi=500, integer=True)
    for k, lo, strict in (("K", 0.0, True), ("D", 0.0, False), ("alpha", 0.0, True),
                          ("tau", 0.0, True), ("mu", None, False), ("sigma", 0.0, True),
                          ("Kv", None, False), ("shape_gain", None, False)):
        dmo[k] = _num(f"handover.dmp.{k}", dm.get(k, hd["dmp"][k]), UNITS[f"handover.dmp.{k}"],
                      lo=lo, strict_lo=strict)
    w_def = hd["dmp"]["weights"] if dmo["n_bases"] == hd["dmp"]["n_bases"] else \
        np.zeros((dmo["n_bases"], 3)).tolist()
    dmo["weights"] = _num("handover.dmp.weights", dm.get("weights", w_def), "m",
                          shape=(dmo["n_bases"], 3))
    h_out["dmp"] = dmo
    for k in ("K_pos", "K_rot"):
        h_out[k] = _num(f"handover.{k}", ho.get(k, hd[k]), "1/s", lo=0.0)
    h_out["goal_offset_m"] = _num("handover.goal_offset_m", ho.get("goal_offset_m", hd["goal_offset_m"]),
                                  "m", shape=(3,))
    qd = _num("handover.delivery_quat_wxyz", ho.get("delivery_quat_wxyz", hd["delivery_quat_wxyz"]),
              "1", shape=(4,))
    nq = float(np.linalg.norm(qd))
    if abs(nq - 1.0) > 1e-3:
        _fail("handover.delivery_quat_wxyz", f"must be a unit quaternion, norm is {nq:.4f}")
    h_out["delivery_quat_wxyz"] = qd
    h_out["orient_start"] = _num("handover.orient_start", ho.get("orient_start", hd["orient_start"]),
                                 "1", lo=0.0, hi=1.0)
    from jaxtele.kinematics import load_chain

    ch = load_chain("lwr4")
    lo_l, hi_l = np.asarray(ch.lower), np.asarray(ch.upper)
    for k in ("q_rest_rad", "q_storage_rad"):
        q = _num(f"handover.{k}", ho.get(k, hd[k]), "rad", shape=(_N_LWR,))
        if np.any(np.asarray(q) < lo_l) or np.any(np.asarray(q) > hi_l):
            _fail(f"handover.{k}", "outside the LWR4+ joint limits")
        h_out[k] = q
    lim = ho.get("limits", {})
    if not isinstance(lim, dict):
        _fail("handover.limits", "expected an object")
    _check_keys(lim, "handover.limits", set(hd["limits"]))
    h_out["limits"] = {}
    for k in hd["limits"]:
        v = _num(f"handover.limits.{k}", lim.get(k, hd["limits"][k]), UNITS[f"handover.limits.{k}"],
                 lo=0.0, strict_lo=True, shape=(_N_LWR,))
        h_out["limits"][k] = v
    if np.any(np.asarray(h_out["limits"]["vel_rad_s"]) > np.asarray(_LWR_VEL) * (1 + 1e-6)):
        _fail("handover.limits.vel_rad_s", "exceeds the LWR4+ velocity limits "
              "110/110/128/128/204/184/184 deg/s")
    out["handover"] = h_out

    # --- watchdog
    wd = cfg.get("watchdog", {})
    if not isinstance(wd, dict):
        _fail("watchdog", "expected an object")
    _check_keys(wd, "watchdog", set(d["watchdog"]))
    out["watchdog"] = {k: _num(f"watchdog.{k}", wd.get(k, dv), UNITS[f"watchdog.{k}"], lo=0.0,
                               strict_lo=True) for k, dv in d["watchdog"].items()}
    prov = cfg.get("provenance", {})
    if not isinstance(prov, dict):
        _fail("provenance", "expected an object")
    out["provenance"] = prov
    return out


def _with_units_stripped(cfg: dict) -> dict:
    """Inverse of the ``{"value", "unit"}`` wrapping (no validation)."""
    def strip(v):
        if isinstance(v, dict):
            if set(v) == {"value", "unit"}:
                return v["value"]
            return {k: strip(x) for k, x in v.items()}
        return v

    return strip(cfg)


def load_config(path) -> dict[str, Any]:
    """Read and validate a tuned-config JSON file (see the module docstring for the schema)."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file {str(p)!r} does not exist") from None
    except OSError as e:
        raise ConfigError(f"config file {str(p)!r}: {e.strerror}") from None
    try:
        cfg = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"config file {str(p)!r} is not valid JSON (line {e.lineno}: {e.msg})") from None
    return validate_config(cfg)


def config_with_units(cfg: dict) -> dict:
    """A validated (bare) config in the self-describing ``{"value", "unit"}`` form."""
    return _with_units(cfg)
