"""Input sources of the real-time loop: synthetic, replay files, UDP JSON, OpenNI/NiTE.

Every source yields :class:`Frame` objects of one *kind*: ``"skeleton"`` (avateering) or
``"hand"`` (handover). ``poll(now)`` is non-blocking and returns the frames that arrived since
the previous call (the loop uses the newest, applies every frame's events).

Frame format (replay JSONL lines and UDP datagrams are the same JSON objects)
-----------------------------------------------------------------------------
Skeleton (avateering)::

    {"t": 12.033,                                   # source timestamp, seconds (any origin)
     "skeleton": [[x, y, z], ... 15 rows],          # millimetres, right-handed, NiTE order
     "confidence": [c0, ... c14],                   # optional, in [0, 1]; default all 1
     "contact": [right, left]}                      # optional pad contacts (0/1) reported by the
                                                    # robot or simulator; default 0 (no lock)

or ``"skeleton": {"head": [x, y, z], "neck": ..., ...}`` by joint name (all 15 NiTE joints:
``head neck left_shoulder right_shoulder left_elbow right_elbow left_hand right_hand torso
left_hip right_hip left_knee right_knee left_foot right_foot``). The retargeting builds the
user's frame from the torso, neck and shoulders, so the camera's orientation does not matter,
but coordinates must be right-handed (mirror NiTE's x if your driver is left-handed).

Hand (handover)::

    {"t": 3.50, "hand": [x, y, z],                  # human hand, metres, robot base frame
     "object": [x, y, z]}                           # optional: object in the hand (H→R goal)

Either kind may carry ``"event": NAME`` (or ``"events": [NAMES]``) to trigger a state-machine
transition (``r2h``, ``h2r``, ``release``, ``grasp``, ``fetch``, ``store``, ``put``, ``remove``,
``abort``, ``stop``); a line with only ``t`` and ``event`` is an event, not a frame. ``null``
inside an array is read as NaN (JSON has no NaN; ``NaN`` literals are accepted too).

CSV replay files have a header row: ``t`` then either ``hand_x,hand_y,hand_z`` (optionally
``object_x,object_y,object_z``) or ``<joint>_x,<joint>_y,<joint>_z`` for all 15 joints
(optionally ``<joint>_conf``), and optionally an ``event`` column. Empty cells and ``nan`` read
as NaN. Replay files are parsed completely when opened: a malformed file is rejected with its
line number before anything runs.
"""

from __future__ import annotations

import csv
import json
import math
import socket
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxtele.errors import SourceError
from jaxtele.runtime._nite import NITE_JOINTS

EVENTS = ("r2h", "h2r", "release", "grasp", "fetch", "store", "put", "remove", "abort", "stop")


@dataclass
class Frame:
    """One input: source timestamp ``t`` (s), kernel inputs ``data`` (None for an event-only
    message) and ``events``."""

    t: float
    data: dict | None
    events: tuple[str, ...] = field(default_factory=tuple)


def _arr(v, shape, what):
    if isinstance(v, dict):
        raise ValueError(f"{what}: expected a list")
    try:
        a = np.asarray([np.nan if x is None else x for x in v] if shape == (3,) or len(shape) == 1
                       else [[np.nan if y is None else y for y in row] for row in v], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected numbers of shape {shape}") from None
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    return a.astype(np.float32)


def _events(obj) -> tuple[str, ...]:
    ev = []
    if "event" in obj:
        ev.append(obj["event"])
    if "events" in obj:
        if not isinstance(obj["events"], list):
            raise ValueError("'events' must be a list")
        ev.extend(obj["events"])
    for e in ev:
        if e not in EVENTS:
            raise ValueError(f"unknown event {e!r} (known: {', '.join(EVENTS)})")
    return tuple(ev)


def parse_frame(obj, kind: str) -> Frame:
    """A JSON object -> :class:`Frame` of ``kind``; raises ``ValueError`` with a short reason."""
    if not isinstance(obj, dict):
        raise ValueError("expected a JSON object")
    if "t" not in obj:
        raise ValueError("missing 't'")
    try:
        t = float(obj["t"])
    except (TypeError, ValueError):
        raise ValueError("'t' is not a number") from None
    events = _events(obj)
    if kind == "skeleton":
        if "skeleton" not in obj:
            if events:
                return Frame(t, None, events)
            raise ValueError("missing 'skeleton'")
        sk = obj["skeleton"]
        if isinstance(sk, dict):
            missing = [j for j in NITE_JOINTS if j not in sk]
            if missing:
                raise ValueError(f"skeleton: missing joint {missing[0]!r}")
            sk = [sk[j] for j in NITE_JOINTS]
        skel = _arr(sk, (len(NITE_JOINTS), 3), "skeleton")
        conf = obj.get("confidence")
        conf = np.ones(len(NITE_JOINTS), np.float32) if conf is None else \
            _arr(conf, (len(NITE_JOINTS),), "confidence")
        cont = obj.get("contact")
        cont = np.zeros(2, np.float32) if cont is None else _arr(cont, (2,), "contact")
        return Frame(t, {"skeleton": skel, "confidence": conf, "contact": cont}, events)
    if kind == "hand":
        if "hand" not in obj:
            if events:
                return Frame(t, None, events)
            raise ValueError("missing 'hand'")
        data = {"hand": _arr(obj["hand"], (3,), "hand")}
        if obj.get("object") is not None:
            data["object"] = _arr(obj["object"], (3,), "object")
        return Frame(t, data, events)
    raise ValueError(f"unknown frame kind {kind!r}")


class Source:
    """Base class: ``start(now)``, ``poll(now) -> list[Frame]``, ``close()``, ``exhausted``."""

    kind = "skeleton"
    exhausted = False
    description = ""

    def start(self, now: float) -> None:  # noqa: B027 - optional hook
        pass

    def poll(self, now: float) -> list[Frame]:
        raise NotImplementedError

    def close(self) -> None:  # noqa: B027 - optional hook
        pass


# ----------------------------------------------------------------------------- replay
def _read_csv(path: Path, kind: str) -> list[Frame]:
    frames = []
    with open(path, newline="") as fh:
        rd = csv.reader(fh)
        try:
            header = next(rd)
        except StopIteration:
            raise SourceError(f"replay file {str(path)!r} is empty") from None
        header = [h.strip() for h in header]
        col = {h: i for i, h in enumerate(header)}
        if "t" not in col:
            raise SourceError(f"replay file {str(path)!r} line 1: CSV header has no 't' column")
        if kind == "hand":
            need = ["hand_x", "hand_y", "hand_z"]
        else:
            need = [f"{j}_{a}" for j in NITE_JOINTS for a in "xyz"]
        miss = [c for c in need if c not in col]
        if miss:
            raise SourceError(f"replay file {str(path)!r} line 1: CSV header lacks column {miss[0]!r}")

        def num(row, name, lineno):
            s = row[col[name]].strip() if col[name] < len(row) else ""
            if s == "" or s.lower() == "nan":
                return math.nan
            try:
                return float(s)
            except ValueError:
                raise SourceError(f"replay file {str(path)!r} line {lineno}: column {name!r} "
                                  f"is not a number ({s[:20]!r})") from None

        for lineno, row in enumerate(rd, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise SourceError(f"replay file {str(path)!r} line {lineno}: {len(row)} cells, "
                                  f"header has {len(header)}")
            t = num(row, "t", lineno)
            if not math.isfinite(t):
                raise SourceError(f"replay file {str(path)!r} line {lineno}: 't' is not finite")
            obj: dict = {"t": t}
            if "event" in col and row[col["event"]].strip():
                obj["event"] = row[col["event"]].strip()
            if kind == "hand":
                obj["hand"] = [num(row, f"hand_{a}", lineno) for a in "xyz"]
                if "object_x" in col:
                    ob = [num(row, f"object_{a}", lineno) for a in "xyz"]
                    if not all(math.isnan(v) for v in ob):
                        obj["object"] = ob
            else:
                obj["skeleton"] = [[num(row, f"{j}_{a}", lineno) for a in "xyz"] for j in NITE_JOINTS]
                if all(f"{j}_conf" in col for j in NITE_JOINTS):
                    obj["confidence"] = [num(row, f"{j}_conf", lineno) for j in NITE_JOINTS]
            try:
                frames.append(parse_frame(obj, kind))
            except ValueError as e:
                raise SourceError(f"replay file {str(path)!r} line {lineno}: {e}") from None
    return frames


def read_replay(path, kind: str) -> list[Frame]:
    """Parse a whole replay file (JSONL or CSV by extension); :class:`SourceError` on any defect."""
    p = Path(path)
    if not p.is_file():
        raise SourceError(f"replay file {str(p)!r} does not exist")
    if p.suffix.lower() == ".csv":
        frames = _read_csv(p, kind)
    else:
        frames = []
        with open(p) as fh:
            for lineno, line in enumerate(fh, start=1):
                if not line.strip() or line.lstrip().startswith("#"):
                    continue
                try:
                    obj = json.loads(line)
                except json.JSONDecodeError as e:
                    raise SourceError(f"replay file {str(p)!r} line {lineno}: not valid JSON "
                                      f"({e.msg})") from None
                try:
                    frames.append(parse_frame(obj, kind))
                except ValueError as e:
                    raise SourceError(f"replay file {str(p)!r} line {lineno}: {e}") from None
    if not frames:
        raise SourceError(f"replay file {str(p)!r} has no frames")
    return frames


class ReplaySource(Source):
    """Frames from a file, delivered at their timestamps relative to the first one."""

    def __init__(self, path, kind: str, *, loop: bool = False):
        self.kind = kind
        self.frames = read_replay(path, kind)
        self.description = f"replay:{path}"
        t0 = self.frames[0].t
        due, m = [], -math.inf
        for f in self.frames:
            m = max(m, f.t - t0)
            due.append(m)
        self._due = due
        self._i = 0
        self._start = 0.0
        self.end_time = due[-1]

    def start(self, now):
        self._start = now

    def poll(self, now):
        out = []
        rel = now - self._start
        while self._i < len(self.frames) and self._due[self._i] <= rel + 1e-9:
            out.append(self.frames[self._i])
            self._i += 1
        self.exhausted = self._i >= len(self.frames)
        return out


# ----------------------------------------------------------------------------- UDP
def parse_hostport(spec: str, what: str, *, need_host: bool) -> tuple[str, int]:
    parts = spec.rsplit(":", 1)
    if need_host and len(parts) != 2:
        raise SourceError(f"{what} {spec!r}: expected HOST:PORT")
    host, port_s = (parts if len(parts) == 2 else ("0.0.0.0", parts[0]))
    try:
        port = int(port_s)
    except ValueError:
        raise SourceError(f"{what} {spec!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise SourceError(f"{what} {spec!r}: port {port} out of range")
    return host or "0.0.0.0", port


def bind_udp(host: str, port: int, what: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        reason = "port in use" if e.errno in (98, 48) else (e.strerror or str(e))
        raise SourceError(f"{what} {host}:{port}: cannot bind ({reason})") from None
    sock.setblocking(False)
    return sock


class UdpSource(Source):
    """JSON frames (one per datagram, format above) on ``udp:[HOST:]PORT``.

    Malformed datagrams are dropped and counted in ``bad_packets``; at most ``max_per_poll``
    datagrams are read per tick (the rest wait for the next one).
    """

    def __init__(self, spec: str, kind: str, *, max_per_poll: int = 256):
        self.kind = kind
        host, port = parse_hostport(spec, "udp source", need_host=False)
        self.sock = bind_udp(host, port, "udp source")
        self.address = self.sock.getsockname()
        self.description = f"udp:{self.address[0]}:{self.address[1]}"
        self.max_per_poll = max_per_poll
        self.bad_packets = 0

    def poll(self, now):
        out = []
        for _ in range(self.max_per_poll):
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            try:
                obj = json.loads(data)
                if isinstance(obj, dict) and "t" not in obj:
                    obj = dict(obj, t=now)
                out.append(parse_frame(obj, self.kind))
            except (ValueError, UnicodeDecodeError):
                self.bad_packets += 1
        return out

    def close(self):
        self.sock.close()


# ----------------------------------------------------------------------------- synthetic
def _min_jerk(u):
    u = min(max(u, 0.0), 1.0)
    return u ** 3 * (10 - 15 * u + 6 * u * u)


_PS_JIT = None


def pose_skeleton(q_right, q_left, *, upper_mm=300.0, fore_mm=280.0):
    """A NiTE skeleton (15,3) mm whose arms have Darwin angles ``q_right``/``q_left`` (3,).

    Uses ``jaxtele.retarget.pose_skeleton`` (sensor frame, compiled once) when that module is
    built; otherwise the inverse of the fallback retargeting (user frame x forward, y left, z up,
    torso at (0, 0, 1000) mm).
    """
    global _PS_JIT
    try:  # pragma: no cover - when jaxtele.retarget is built
        from jaxtele.retarget import pose_skeleton as _ps
    except ImportError:
        _ps = None
    if _ps is not None:
        if _PS_JIT is None:
            import jax

            _PS_JIT = jax.jit(_ps)
        return np.asarray(_PS_JIT(np.asarray(q_right, np.float32), np.asarray(q_left, np.float32)),
                          np.float32)
    J = {n: i for i, n in enumerate(NITE_JOINTS)}
    sk = np.zeros((15, 3))
    base = np.array([0.0, 0.0, 1000.0])
    sk[J["torso"]] = base
    sk[J["neck"]] = base + [0, 0, 250]
    sk[J["head"]] = base + [0, 0, 420]
    for side, sgn, q in (("right", -1.0, q_right), ("left", 1.0, q_left)):
        th1, th3, th5 = (float(v) for v in q)
        sh = base + [0, sgn * 180.0, 230.0]
        u = np.array([math.cos(th3) * math.sin(th1), sgn * math.sin(th3), -math.cos(th3) * math.cos(th1)])
        fwd = np.array([1.0, 0.0, 0.0]) - u[0] * u
        if np.linalg.norm(fwd) < 1e-6:
            fwd = np.array([0.0, 0.0, 1.0]) - u[2] * u
        fwd /= np.linalg.norm(fwd)
        f = math.cos(th5) * u + math.sin(th5) * fwd
        el = sh + upper_mm * u
        sk[J[f"{side}_shoulder"]] = sh
        sk[J[f"{side}_elbow"]] = el
        sk[J[f"{side}_hand"]] = el + fore_mm * f
        sk[J[f"{side}_hip"]] = base + [0, sgn * 100.0, -200.0]
        sk[J[f"{side}_knee"]] = base + [0, sgn * 100.0, -600.0]
        sk[J[f"{side}_foot"]] = base + [0, sgn * 100.0, -1000.0]
    return sk.astype(np.float32)


class SyntheticSource(Source):
    """A simulated user (avateering) or handover partner, sampled at the sensor rate.

    *Skeleton*: both arms make minimum-jerk reaches (Flash & Hogan) between random arm poses
    every ``reach_s`` seconds, with a 9 Hz tremor, 4 mm Kinect-like joint jitter and a 30 ms
    sensor latency, seen at ``rate_hz`` (30). *Hand*: the partner's hand reaches with a
    minimum-jerk profile from a rest point to a handover site in front of the robot, holds with
    tremor, then withdraws; the script also emits the state-machine events of one R→H and one
    H→R handover per ``cycle_s``. Deterministic for a given ``seed``.
    """

    def __init__(self, kind: str, *, rate_hz: float = 30.0, seed: int = 0, reach_s: float = 1.5,
                 cycle_s: float = 8.0, site=(0.60, 0.15, 0.42), rest=(0.95, -0.30, 0.30)):
        self.kind = kind
        self.period = 1.0 / float(rate_hz)
        self.rng = np.random.default_rng(seed)
        self.reach_s = reach_s
        self.cycle_s = cycle_s
        self.site = np.asarray(site, float)
        self.rest = np.asarray(rest, float)
        self.description = f"synthetic:{kind}@{rate_hz:g}Hz seed={seed}"
        self._next = 0.0
        self._start = 0.0
        self._wp = [np.array([[0.2, 0.3, 0.4], [0.2, 0.3, 0.4]])]
        self._lo = np.array([-0.4, 0.0, 0.0])
        self._hi = np.array([1.4, 1.2, 1.8])

    def start(self, now):
        self._start = now
        self._next = 0.0
        if self.kind == "skeleton":  # compile the skeleton model before the loop starts
            pose_skeleton(np.zeros(3), np.zeros(3))

    def _arm_pose(self, t):
        k = int(t // self.reach_s)
        while len(self._wp) <= k + 1:
            self._wp.append(self.rng.uniform(self._lo, self._hi, size=(2, 3)))
        u = _min_jerk((t - k * self.reach_s) / self.reach_s)
        q = self._wp[k] + u * (self._wp[k + 1] - self._wp[k])
        return q + 0.01 * math.sin(2 * math.pi * 9.0 * t)

    def _hand(self, t):
        tc = t % self.cycle_s
        half = self.cycle_s / 2
        tp = tc % half  # each half-cycle: reach (0.3-1.3 s), hold, withdraw (half-1.2 .. half-0.2)
        if tp < 0.3:
            u = 0.0
        elif tp < 1.3:
            u = _min_jerk(tp - 0.3)
        elif tp < half - 1.2:
            u = 1.0
        else:
            u = 1.0 - _min_jerk(tp - (half - 1.2))
        p = self.rest + u * (self.site - self.rest)
        return p + 0.002 * np.array([math.sin(2 * math.pi * 9 * t), math.cos(2 * math.pi * 8 * t), 0.0])

    def _events_between(self, t_a, t_b):
        """Scripted events with times in (t_a, t_b]: r2h at 0.2 s, h2r half a cycle later."""
        ev = []
        for off, name in ((0.2, "r2h"), (self.cycle_s / 2 + 0.2, "h2r")):
            n = math.floor((t_b - off) / self.cycle_s)
            tev = off + n * self.cycle_s
            if n >= 0 and t_a < tev <= t_b:
                ev.append(name)
        return tuple(ev)

    def poll(self, now):
        out = []
        rel = now - self._start
        if rel - self._next > 5 * self.period:  # fell behind (paused process): skip, don't flood
            self._next = self.period * math.floor(rel / self.period)
        while self._next <= rel + 1e-9:
            t = self._next
            t_seen = max(t - 0.03, 0.0)  # sensor latency
            if self.kind == "skeleton":
                q = self._arm_pose(t_seen)
                sk = pose_skeleton(q[0], q[1]) + self.rng.normal(0.0, 4.0, size=(15, 3)).astype(np.float32)
                data = {"skeleton": sk.astype(np.float32), "confidence": np.ones(15, np.float32),
                        "contact": np.zeros(2, np.float32)}
                ev = ()
            else:
                data = {"hand": self._hand(t_seen).astype(np.float32)}
                data["object"] = data["hand"].copy()
                ev = self._events_between(t - self.period, t)
            out.append(Frame(t, data, ev))
            self._next += self.period
        return out


# ----------------------------------------------------------------------------- OpenNI
class OpenNISource(Source):  # pragma: no cover - needs a sensor and the optional 'openni' extra
    """Kinect skeletons through OpenNI 2 / NiTE 2 (``pip install jaxtele[kinect]``).

    The ``openni`` package is imported lazily; NiTE's real-world coordinates (mm) are mirrored in
    x to make them right-handed. Only the first tracked user is used.
    """

    def __init__(self, kind: str):
        if kind != "skeleton":
            raise SourceError("openni source provides skeletons; use it with an avateering bundle run")
        try:
            from openni import nite2, openni2
        except ImportError:
            raise SourceError("openni source needs the optional 'openni' package "
                              "(pip install 'jaxtele[kinect]') and OpenNI2/NiTE2 runtimes") from None
        try:
            openni2.initialize()
            nite2.initialize()
            self._tracker = nite2.UserTracker(openni2.Device.open_any())
        except Exception as e:
            raise SourceError(f"openni source: cannot open a sensor ({e})") from None
        self._nite = nite2
        self.kind = kind
        self.description = "openni"
        self._names = {n: getattr(nite2.JointType, "NITE_JOINT_" + n.upper()) for n in NITE_JOINTS}

    def poll(self, now):
        frame = self._tracker.read_frame()
        for user in frame.users:
            if user.is_new():
                self._tracker.start_skeleton_tracking(user.id)
            if user.skeleton.state != self._nite.SkeletonState.NITE_SKELETON_TRACKED:
                continue
            sk = np.zeros((15, 3), np.float32)
            conf = np.zeros(15, np.float32)
            for i, n in enumerate(NITE_JOINTS):
                j = user.skeleton.joints[self._names[n]]
                sk[i] = (-j.position.x, j.position.y, j.position.z)
                conf[i] = j.positionConfidence
            return [Frame(frame.timestamp * 1e-6, {"skeleton": sk, "confidence": conf,
                                                   "contact": np.zeros(2, np.float32)})]
        return []

    def close(self):
        try:
            self._nite.unload()
        except Exception:
            pass


def open_source(spec: str, kind: str, *, seed: int = 0, sensor_rate_hz: float = 30.0) -> Source:
    """``synthetic`` | ``replay:FILE`` | ``udp:[HOST:]PORT`` | ``openni`` -> a :class:`Source`."""
    if spec == "synthetic":
        return SyntheticSource(kind, rate_hz=sensor_rate_hz, seed=seed)
    if spec.startswith("replay:"):
        return ReplaySource(spec[len("replay:"):], kind)
    if spec.startswith("udp:"):
        return UdpSource(spec[len("udp:"):], kind)
    if spec == "openni":
        return OpenNISource(kind)
    raise SourceError(f"unknown source {spec!r}; expected synthetic, replay:FILE, udp:PORT or openni")
