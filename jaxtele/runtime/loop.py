"""The real-time loop: rate control, watchdog, controllers (state machine + interpolation), replay.

Each tick ``k`` (scheduled at ``t_k = k / rate``):

1. poll the source (non-blocking), check the newest frame with the
   :class:`~jaxtele.runtime.watchdog.FrameGuard` (NaN, range, stale, jump -> *held*);
2. collect events (scripted ``--event T:NAME``, events inside frames, the UDP event port);
3. ``controller.step(t_k, frame_or_None, events, lost)`` -> command (deterministic in its inputs);
4. write the command to the sinks; record latency (wake-up to sinks written) and whether the
   tick ended after the next tick's start (a deadline miss).

Controllers call only compiled executables of a loaded bundle (``Bundle.compile()``): the loop
never traces or compiles; it checks this with a ``jax.monitoring`` listener and reports
``compiles_during_loop`` (always 0 unless something is wrong) in the stats.

* :class:`HandoverController` — seed 2 §III-E's coordinating state machine at the control rate
  (100 Hz), DMP tick during the approaches, ruckig jerk-limited interpolation of every command.
  States: ``IDLE_WITH_OBJECT``, ``IDLE_EMPTY``, ``R2H_APPROACH`` -> ``R2H_RELEASE`` (robot to
  human), ``H2R_APPROACH`` -> ``H2R_GRASP`` (human to robot), ``STORAGE_PUT`` / ``STORAGE_TAKE``
  (storage location), ``MANUAL_PUT`` / ``MANUAL_REMOVE`` (experimenter puts/removes the object),
  ``RETURN`` (joint-space motion to rest) and ``SAFE_REST`` (source lost). Events: see
  :data:`TRANSITIONS`. Contact (the human holds the object / the object is in the robot's hand)
  is detected as in the seed's approach trials — by an operator event (``release``/``grasp``) —
  or, with ``auto_contact``, when the DMP has converged on the goal (within ``contact_m`` for
  ``contact_s``), a stand-in for the torque-based detection.
* :class:`AvateeringController` — seed 1: the avateering tick at the sensor rate, servo-rate
  interpolation; source lost -> slow move to the rest pose, avateering resumes on new frames.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import time
from pathlib import Path

import numpy as np

from jaxtele.errors import ConfigError, SourceError
from jaxtele.runtime.interp import JerkLimiter, ServoInterpolator
from jaxtele.runtime.watchdog import FrameGuard, TickStats, cpu_times

#: state -> {event: next state}; events not listed for a state are rejected (counted, logged)
TRANSITIONS = {
    "IDLE_WITH_OBJECT": {"r2h": "R2H_APPROACH", "store": "STORAGE_PUT", "remove": "MANUAL_REMOVE"},
    "IDLE_EMPTY": {"h2r": "H2R_APPROACH", "fetch": "STORAGE_TAKE", "put": "MANUAL_PUT"},
    "R2H_APPROACH": {"release": "R2H_RELEASE", "abort": "RETURN"},
    "H2R_APPROACH": {"grasp": "H2R_GRASP", "abort": "RETURN"},
    "R2H_RELEASE": {},
    "H2R_GRASP": {},
    "STORAGE_PUT": {"abort": "RETURN"},
    "STORAGE_TAKE": {"abort": "RETURN"},
    "MANUAL_PUT": {},
    "MANUAL_REMOVE": {},
    "RETURN": {},
    "SAFE_REST": {},
}
STATES = tuple(TRANSITIONS)
GRIPPER_S = 0.5  # time to open/close the hand


# ----------------------------------------------------------------------------- compile watch
class _CompileWatch:
    """Counts JAX tracing/lowering/compilation events (process-wide ``jax.monitoring`` hook)."""

    _installed = False
    active = False
    events: dict = {}

    @classmethod
    def install(cls):
        if cls._installed:
            return
        import jax

        def _listener(name, *args, **kwargs):
            if cls.active and "compile" in name:
                cls.events[name] = cls.events.get(name, 0) + 1

        jax.monitoring.register_event_duration_secs_listener(_listener)
        cls._installed = True

    @classmethod
    def start(cls):
        cls.install()
        cls.events = {}
        cls.active = True

    @classmethod
    def stop(cls) -> dict:
        cls.active = False
        return dict(cls.events)


def _np(tree):
    return {k: np.asarray(v) for k, v in tree.items()}


# ----------------------------------------------------------------------------- controllers
class HandoverController:
    """The handover arm: state machine + DMP kernel + jerk-limited interpolation (see module)."""

    kind = "hand"
    robot = "lwr4"

    def __init__(self, kernels: dict, cfg: dict, *, auto_contact: bool = True,
                 contact_m: float = 0.03, contact_s: float = 0.3,
                 initial_state: str = "IDLE_WITH_OBJECT"):
        ho = cfg["handover"]
        self.k_init, self.k_tick = kernels["handover_init"], kernels["handover_tick"]
        self.dt = 1.0 / ho["control_rate_hz"]
        self.q_rest = np.asarray(ho["q_rest_rad"], float)
        self.q_storage = np.asarray(ho["q_storage_rad"], float)
        from jaxtele.kinematics import load_chain

        ch = load_chain("lwr4")
        self.lower, self.upper = np.asarray(ch.lower), np.asarray(ch.upper)
        lim = ho["limits"]
        self.v_max = np.minimum(np.asarray(lim["vel_rad_s"]), np.asarray(ch.vel_limit))
        self.jl = JerkLimiter(self.q_rest, self.dt, self.v_max, lim["acc_rad_s2"],
                              lim["jerk_rad_s3"], self.lower, self.upper)
        if initial_state not in ("IDLE_WITH_OBJECT", "IDLE_EMPTY"):
            raise ConfigError(f"initial state must be IDLE_WITH_OBJECT or IDLE_EMPTY, got {initial_state!r}")
        self.state = initial_state
        self.has_object = initial_state == "IDLE_WITH_OBJECT"
        self.gripper = 1.0 if self.has_object else 0.0
        self.auto_contact, self.contact_m, self.contact_s = auto_contact, contact_m, contact_s
        self.kstate = None
        self.t_enter = 0.0
        self.t_near = None
        self.sub = ""
        self.rejected: list = []
        self.transitions: list = []
        self.kernel_calls = 0
        self._info = {"w_g": 0.0, "err_pos": 0.0, "goal_dist": float("nan")}

    @property
    def q0(self):
        return self.q_rest

    def _enter(self, t, new):
        self.transitions.append((round(t, 6), self.state, new))
        self.state, self.t_enter, self.sub, self.t_near = new, t, "", None
        if new in ("R2H_APPROACH", "H2R_APPROACH"):
            self.kstate = self.k_init(self.jl.q.astype(np.float32))
            self.kernel_calls += 1

    def _arrived(self, q_goal):
        return np.max(np.abs(self.jl.q - q_goal)) < 2e-3 and np.max(np.abs(self.jl.qd)) < 2e-2

    def step(self, t, frame, events, lost):
        for ev in events:
            nxt = TRANSITIONS[self.state].get(ev)
            if nxt is None or (lost and nxt in ("R2H_APPROACH", "H2R_APPROACH")):
                if ev != "stop":
                    self.rejected.append((round(t, 6), self.state, ev))
                continue
            self._enter(t, nxt)
        if lost and self.state in ("R2H_APPROACH", "H2R_APPROACH"):
            self._enter(t, "SAFE_REST")
        st = self.state
        q_t, v_t = None, None
        if st in ("IDLE_WITH_OBJECT", "IDLE_EMPTY", "RETURN", "SAFE_REST"):
            q_t = self.q_rest
            if st in ("RETURN", "SAFE_REST") and self._arrived(self.q_rest) and not lost:
                self._enter(t, "IDLE_WITH_OBJECT" if self.has_object else "IDLE_EMPTY")
        elif st in ("R2H_APPROACH", "H2R_APPROACH"):
            if frame is not None:
                tgt = frame["hand"] if st == "R2H_APPROACH" else frame.get("object", frame["hand"])
                fr = {"target": np.asarray(tgt, np.float32), "fresh": np.float32(1.0)}
            else:
                fr = {"target": np.zeros(3, np.float32), "fresh": np.float32(0.0)}
            ks = dict(self.kstate)
            ks["q"] = self.jl.q.astype(np.float32)  # feed back the commanded (tracked) position
            self.kstate, kcmd, kinfo = self.k_tick(ks, fr)
            self.kernel_calls += 1
            kcmd, kinfo = _np(kcmd), _np(kinfo)
            q_t, v_t = kcmd["q"].astype(float), kcmd["qdot"].astype(float)
            x = np.asarray(self.kstate["x"])
            g = np.asarray(self.kstate["goal"])
            gd = float(np.linalg.norm(x - g))
            self._info = {"w_g": float(kinfo["w_g"]), "err_pos": float(kinfo["err_pos"]),
                          "goal_dist": gd}
            near = gd < self.contact_m and float(kinfo["err_pos"]) < self.contact_m
            if self.auto_contact and float(kinfo["w_g"]) > 0.9 and near:
                self.t_near = t if self.t_near is None else self.t_near
                if t - self.t_near >= self.contact_s - 1e-9:
                    self._enter(t, "R2H_RELEASE" if st == "R2H_APPROACH" else "H2R_GRASP")
            else:
                self.t_near = None
        elif st in ("R2H_RELEASE", "H2R_GRASP", "MANUAL_PUT", "MANUAL_REMOVE"):
            q_t = self.jl.q if st in ("R2H_RELEASE", "H2R_GRASP") else self.q_rest
            closing = st in ("H2R_GRASP", "MANUAL_PUT")
            self.gripper = 1.0 if closing else 0.0
            if t - self.t_enter >= GRIPPER_S - 1e-9:
                self.has_object = closing
                nxt = "RETURN" if st in ("R2H_RELEASE", "H2R_GRASP") else \
                    ("IDLE_WITH_OBJECT" if closing else "IDLE_EMPTY")
                self._enter(t, nxt)
        elif st in ("STORAGE_PUT", "STORAGE_TAKE"):
            q_t = self.q_storage
            if self.sub == "" and self._arrived(self.q_storage):
                self.sub, self.t_sub = "actuate", t
            if self.sub == "actuate":
                closing = st == "STORAGE_TAKE"
                self.gripper = 1.0 if closing else 0.0
                if t - self.t_sub >= GRIPPER_S - 1e-9:
                    self.has_object = closing
                    self._enter(t, "RETURN")
        if v_t is not None:
            q, qd, _ = self.jl.step_velocity(v_t)
        else:
            q, qd, _ = self.jl.step(self.jl.q if q_t is None else q_t)
        cmd = {"q": q.tolist(), "qdot": qd.tolist(), "gripper": self.gripper}
        info = dict(self._info, authority=self._info["w_g"])
        return cmd, info


class AvateeringController:
    """Darwin-OP arms: avateering tick per sensor frame, servo-rate interpolation (see module)."""

    kind = "skeleton"
    robot = "darwin"

    def __init__(self, kernels: dict, cfg: dict, *, servo_dt: float, rest_speed: float = 0.3):
        av = cfg["avateering"]
        self.k_init, self.k_tick = kernels["avateering_init"], kernels["avateering_tick"]
        self.dt = float(servo_dt)
        self.q_rest = np.asarray(av["q_rest_rad"], float)
        from jaxtele.kinematics import load_chain

        r, l = load_chain("darwin_right_arm"), load_chain("darwin_left_arm")
        self.lower = np.stack([np.asarray(r.lower), np.asarray(l.lower)])
        self.upper = np.stack([np.asarray(r.upper), np.asarray(l.upper)])
        self.v_max = np.stack([np.asarray(r.vel_limit), np.asarray(l.vel_limit)])
        self.interp = ServoInterpolator(self.q_rest, 1.0 / av["sensor_rate_hz"], self.v_max,
                                        self.lower, self.upper)
        self.kstate = self.k_init(self.q_rest.astype(np.float32))
        self.rest_speed = rest_speed
        self.state = "AVATEERING"
        self.rejected: list = []
        self.transitions: list = []
        self.kernel_calls = 1
        self.has_object = False
        self._info = {"valid": 0.0, "authority": [0.0, 0.0]}

    @property
    def q0(self):
        return self.q_rest

    def step(self, t, frame, events, lost):
        for ev in events:
            if ev != "stop":
                self.rejected.append((round(t, 6), self.state, ev))
        if lost and self.state != "SAFE_REST":
            self.transitions.append((round(t, 6), self.state, "SAFE_REST"))
            self.state = "SAFE_REST"
            self.interp.set_target(t, self.q_rest)
        elif not lost and self.state == "SAFE_REST" and frame is not None:
            self.transitions.append((round(t, 6), self.state, "AVATEERING"))
            self.state = "AVATEERING"
            self.kstate = self.k_init(self.interp.q.astype(np.float32))
            self.kernel_calls += 1
        if self.state == "AVATEERING" and frame is not None:
            self.kstate, kcmd, kinfo = self.k_tick(self.kstate, frame)
            self.kernel_calls += 1
            kinfo = _np(kinfo)
            self.interp.set_target(t, np.asarray(kcmd["q"], float))
            self._info = {"valid": float(kinfo["valid"]), "authority": kinfo["authority"].tolist()}
        v_scale = self.rest_speed if self.state == "SAFE_REST" else 1.0
        q, qd = self.interp.sample(t, self.dt, v_scale)
        return {"q": q.tolist(), "qdot": qd.tolist()}, dict(self._info)


def make_controller(mode, kernels, cfg, *, rate_hz, auto_contact=True, initial_state="IDLE_WITH_OBJECT"):
    if mode == "handover":
        want = cfg["handover"]["control_rate_hz"]
        if abs(rate_hz - want) > 1e-9:
            raise ConfigError(f"--rate {rate_hz:g}: the handover kernel was exported for "
                              f"{want:g} Hz (its DMP step); re-export with another control_rate_hz")
        return HandoverController(kernels, cfg, auto_contact=auto_contact, initial_state=initial_state)
    if mode == "avateering":
        return AvateeringController(kernels, cfg, servo_dt=1.0 / rate_hz)
    raise ConfigError(f"unknown mode {mode!r}; expected avateering or handover")


# ----------------------------------------------------------------------------- the loop
def _frame_to_json(data):
    return None if data is None else {k: np.asarray(v).tolist() for k, v in data.items()}


def _frame_from_json(d):
    return None if d is None else {k: np.asarray(v, np.float32) for k, v in d.items()}


class _Stop(Exception):
    pass


def run_loop(controller, source, sinks, guard: FrameGuard, *, rate_hz: float,
             duration_s: float | None = None, realtime: bool = True,
             scheduled_events=(), event_socket=None, max_ticks: int | None = None,
             stop_after_source: float = 0.5, rt_priority: int | None = None) -> dict:
    """Run ticks until ``duration_s``, a ``stop`` event, the end of a replay, or Ctrl-C.

    Returns the statistics dict (see :class:`~jaxtele.runtime.watchdog.TickStats`) with the
    run's extras. Sinks are closed (logs finalised) in every case. ``rt_priority`` (Linux, needs
    the privilege) runs the loop thread under ``SCHED_FIFO`` at that priority and restores the
    normal policy afterwards; ``rt_priority_applied`` in the stats says whether it took effect.
    """
    period = 1.0 / rate_hz
    stats = TickStats(period)
    sched = sorted((float(t), str(e)) for t, e in scheduled_events)
    si = 0
    k = 0
    interrupted = False
    superseded = 0
    max_vel_ratio = 0.0
    v_lim = np.asarray(controller.v_max, float).reshape(-1)
    bad_events = 0
    prev_int = signal.getsignal(signal.SIGTERM)

    def _term(signum, frame):
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, _term)
    except ValueError:  # not in the main thread
        prev_int = None
    source.start(0.0)
    rt_applied = False
    if rt_priority and realtime and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(rt_priority)))
            rt_applied = True
        except (OSError, ValueError):
            rt_applied = False
    max_wake_late = 0.0
    cpu0 = cpu_times()
    gc.collect()
    gc.disable()
    _CompileWatch.start()
    clock = time.perf_counter
    t_start = clock()
    end_reason = "duration"
    try:
        while True:
            t_k = k * period
            if duration_s is not None and t_k >= duration_s - 1e-9:
                break
            if max_ticks is not None and k >= max_ticks:
                end_reason = "max_ticks"
                break
            if realtime:
                now = clock()
                wait = t_start + t_k - now
                if wait > 0:
                    time.sleep(wait)
            t_wake = clock()
            if realtime:
                max_wake_late = max(max_wake_late, t_wake - (t_start + t_k))
            now_rel = (t_wake - t_start) if realtime else t_k
            frames = source.poll(now_rel)
            events = []
            for f in frames:
                events.extend(f.events)
            while si < len(sched) and sched[si][0] <= t_k + 1e-9:
                events.append(sched[si][1])
                si += 1
            if event_socket is not None:
                for _ in range(32):
                    try:
                        msg = json.loads(event_socket.recv(4096))
                        ev = msg.get("event") if isinstance(msg, dict) else msg
                        from jaxtele.runtime.sources import EVENTS
                        if ev in EVENTS:
                            events.append(ev)
                        else:
                            bad_events += 1
                    except (BlockingIOError, InterruptedError):
                        break
                    except (ValueError, UnicodeDecodeError, OSError):
                        bad_events += 1
            use, held = None, []
            for f in frames:  # every frame is checked in arrival order; the newest good one is used
                if f.data is None:
                    continue
                reason = guard.check(f, t_k)
                if reason is not None:
                    held.append(reason)
                    continue
                if use is not None:
                    superseded += 1
                use = f.data
            lost = guard.lost(t_k)
            cmd, info = controller.step(t_k, use, events, lost)
            vr = float(np.max(np.abs(np.asarray(cmd["qdot"]).reshape(-1)) / v_lim))
            max_vel_ratio = max(max_vel_ratio, vr)
            rec = {"type": "tick", "k": k, "t": t_k, "frame": _frame_to_json(use), "held": held or None,
                   "lost": bool(lost), "events": events, "state": controller.state,
                   "cmd": cmd, "info": info,
                   "lat_ms": round((clock() - t_wake) * 1e3, 4)}
            for s in sinks:
                s.write(rec)
            t_end = clock()
            lat = t_end - t_wake
            # deadline: the end of this tick's slot (= the next tick's scheduled start)
            missed = (t_end - (t_start + t_k) > period) if realtime else (lat > period)
            stats.record(lat, missed)
            k += 1
            if "stop" in events:
                end_reason = "stop event"
                break
            if getattr(source, "exhausted", False) and duration_s is None:
                end_t = getattr(source, "end_time", t_k)
                if t_k >= end_t + stop_after_source:
                    end_reason = "end of replay"
                    break
    except KeyboardInterrupt:
        interrupted = True
        end_reason = "interrupted"
    finally:
        compiles = _CompileWatch.stop()
        gc.enable()
        cpu1 = cpu_times()
        steal = None
        if cpu0 is not None and cpu1 is not None and cpu1[0] > cpu0[0]:
            steal = (cpu1[1] - cpu0[1]) / (cpu1[0] - cpu0[0])
        if rt_applied:
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        if prev_int is not None:
            try:
                signal.signal(signal.SIGTERM, prev_int)
            except ValueError:
                pass
        extra = {
            "mode": "handover" if isinstance(controller, HandoverController) else "avateering",
            "rate_hz": rate_hz, "duration_s": k * period, "realtime": realtime,
            "end_reason": end_reason, "interrupted": interrupted,
            "compiles_during_loop": int(sum(compiles.values())), "compile_events": compiles,
            "kernel_calls": controller.kernel_calls, "superseded_frames": superseded,
            "rejected_events": [list(r) for r in controller.rejected], "bad_events": bad_events,
            "transitions": [list(r) for r in controller.transitions],
            "final_state": controller.state, "max_vel_ratio": max_vel_ratio,
            "max_wake_late_ms": max_wake_late * 1e3, "rt_priority_applied": rt_applied,
            "cpu_steal_frac": steal, "load_avg": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "source": getattr(source, "description", ""),
        }
        if hasattr(controller, "jl"):
            extra["ruckig_errors"] = controller.jl.errors
        if hasattr(source, "bad_packets"):
            extra["bad_packets"] = source.bad_packets
        for s in sinks:
            if hasattr(s, "max_track_err"):
                extra["sim_max_tracking_err_rad"] = s.max_track_err
        summary = stats.summary(guard, extra)
        for s in sinks:
            try:
                s.close(summary)
            except OSError:
                pass
        try:
            source.close()
        except OSError:
            pass
    return summary


# ----------------------------------------------------------------------------- public entry
def _sniff_mode(source_spec: str) -> str:
    if source_spec.startswith("replay:"):
        p = Path(source_spec[len("replay:"):])
        try:
            head = p.open().read(4096)
        except OSError:
            raise SourceError(f"replay file {str(p)!r} does not exist or cannot be read") from None
        return "avateering" if "skeleton" in head or "head_x" in head else "handover"
    return "handover"


def run(bundle, source: str = "synthetic", sinks=("mujoco",), *, mode: str = "auto",
        rate_hz: float | None = None, duration_s: float | None = None, realtime: bool = True,
        events=(), event_port: int | None = None, stats_path=None, seed: int = 0,
        auto_contact: bool = True, initial_state: str = "IDLE_WITH_OBJECT",
        viewer="auto", max_ticks: int | None = None, rt_priority: int | None = None) -> dict:
    """Load a bundle and run the real-time loop (what ``jaxtele run`` does).

    Args:
      bundle: a bundle folder or a loaded :class:`~jaxtele.export.Bundle`.
      source: ``synthetic`` | ``replay:FILE`` | ``udp:[HOST:]PORT`` | ``openni``.
      sinks: any of ``mujoco``, ``udp:HOST:PORT``, ``log:FILE``.
      mode: ``avateering`` | ``handover`` | ``auto`` (replay files by content, else handover).
      rate_hz: loop rate; default the handover control rate (100 Hz) or the avateering servo
        rate (125 Hz).
      duration_s: run length; ``None`` runs until the replay ends, a ``stop`` event or Ctrl-C.
      realtime: sleep to the schedule (``False``: virtual clock, as fast as possible).
      events: ``(t_s, name)`` pairs injected into the state machine.
      event_port: also read ``{"event": NAME}`` datagrams on this UDP port (127.0.0.1... any).
      stats_path: write the statistics JSON here (atomically) at the end.
      rt_priority: run the loop thread under SCHED_FIFO at this priority (Linux, privileged).

    Everything that can fail (bundle, source, ports, files) is checked before the first tick, so
    a failed start leaves no files behind.
    """
    import jax

    from jaxtele.export.bundle import Bundle, load_bundle
    from jaxtele.runtime.sinks import LogSink, MujocoSink, UdpSink
    from jaxtele.runtime.sources import bind_udp, open_source

    # execute kernels on the calling thread: no hand-off to XLA's dispatch thread per tick
    # (fully effective when set before the process's first JAX computation, as in `jaxtele run`)
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    b = bundle if isinstance(bundle, Bundle) else load_bundle(bundle)
    cfg = b.config
    if mode == "auto":
        mode = _sniff_mode(source)
    if mode not in ("avateering", "handover"):
        raise ConfigError(f"--mode {mode!r}: expected avateering, handover or auto")
    if rate_hz is None:
        rate_hz = cfg["handover"]["control_rate_hz"] if mode == "handover" else cfg["avateering"]["servo_rate_hz"]
    if not (rate_hz > 0 and np.isfinite(rate_hz)):
        raise ConfigError(f"--rate {rate_hz}: must be > 0")
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration {duration_s}: must be > 0")
    stats_path = Path(stats_path) if stats_path is not None else None
    if stats_path is not None and not stats_path.parent.is_dir():
        raise ConfigError(f"--json {str(stats_path)!r}: folder does not exist")
    from jaxtele.runtime.sources import EVENTS

    for t, e in events:
        if e not in EVENTS:
            raise ConfigError(f"--event {t}:{e}: unknown event (known: {', '.join(EVENTS)})")
    if mode == "handover" and abs(rate_hz - cfg["handover"]["control_rate_hz"]) > 1e-9:
        raise ConfigError(f"--rate {rate_hz:g}: the handover kernel was exported for "
                          f"{cfg['handover']['control_rate_hz']:g} Hz (its DMP step); re-export "
                          "with another control_rate_hz")
    for spec in sinks:
        if spec.startswith("log:") and not Path(spec[4:]).parent.is_dir():
            raise ConfigError(f"log file {spec[4:]!r}: folder does not exist")
        if not (spec == "mujoco" or spec.startswith("log:") or spec.startswith("udp:")):
            raise ConfigError(f"unknown sink {spec!r}; expected mujoco, udp:HOST:PORT or log:FILE")
    kind = "hand" if mode == "handover" else "skeleton"
    src = open_source(source, kind, seed=seed, sensor_rate_hz=cfg["avateering"]["sensor_rate_hz"])
    opened = []
    ev_sock = None
    try:
        if event_port is not None:
            ev_sock = bind_udp("0.0.0.0", int(event_port), "event port")
        kernels = b.compile([f"{mode}_init", f"{mode}_tick"])
        controller = make_controller(mode, kernels, cfg, rate_hz=rate_hz, auto_contact=auto_contact,
                                     initial_state=initial_state)
        wd = cfg["watchdog"]
        guard = FrameGuard(kind, **wd)
        # warm-up: every kernel once more through the controller path (first-call costs)
        _warm(kernels, b)
        header = {"bundle": str(b.path), "content_hash": b.manifest["content_hash"], "mode": mode,
                  "rate_hz": rate_hz, "source": source, "seed": seed, "auto_contact": auto_contact,
                  "initial_state": initial_state, "created_unix": time.time()}
        for spec in sinks:
            if spec == "mujoco":
                opened.append(MujocoSink(controller.robot, 1.0 / rate_hz, controller.q0, viewer=viewer))
            elif spec.startswith("udp:"):
                opened.append(UdpSink(spec[4:], controller.robot))
            elif spec.startswith("log:"):
                opened.append(LogSink(spec[4:], header))
            else:
                raise ConfigError(f"unknown sink {spec!r}; expected mujoco, udp:HOST:PORT or log:FILE")
    except BaseException:
        for s in opened:
            s.abort()
        src.close()
        if ev_sock is not None:
            ev_sock.close()
        raise
    try:
        summary = run_loop(controller, src, opened, guard, rate_hz=rate_hz, duration_s=duration_s,
                           realtime=realtime, scheduled_events=events, event_socket=ev_sock,
                           max_ticks=max_ticks, rt_priority=rt_priority)
    finally:
        if ev_sock is not None:
            ev_sock.close()
    summary["bundle_content_hash"] = b.manifest["content_hash"]
    if stats_path is not None:
        tmp = stats_path.with_name(stats_path.name + ".partial")
        tmp.write_text(json.dumps(summary, indent=1) + "\n")
        tmp.replace(stats_path)
    return summary


def _warm(kernels, b):
    for name, fn in kernels.items():
        out = fn(*b.example_args(name))
        import jax

        jax.block_until_ready(out)
        out = fn(*b.example_args(name))
        jax.block_until_ready(out)


# ----------------------------------------------------------------------------- replay of a log
def replay_log(log_path, bundle=None) -> dict:
    """Re-run a tick log through the bundle's kernels and compare the commands.

    The controllers are deterministic in (tick time, frame used, events, lost flag), which the
    log records, so a replay must reproduce every command bit for bit. Returns
    ``{"ticks", "mismatches", "max_abs_diff", "equal"}``.
    """
    from jaxtele.errors import BundleError
    from jaxtele.export.bundle import Bundle, load_bundle

    p = Path(log_path)
    if not p.is_file():
        raise SourceError(f"log file {str(p)!r} does not exist")
    lines = p.read_text().splitlines()
    try:
        recs = [json.loads(x) for x in lines if x.strip()]
    except json.JSONDecodeError as e:
        raise SourceError(f"log file {str(p)!r} is not valid JSON Lines ({e.msg})") from None
    if not recs or recs[0].get("type") != "header":
        raise SourceError(f"log file {str(p)!r} has no header line")
    h = recs[0]
    b = bundle if isinstance(bundle, Bundle) else load_bundle(bundle or h["bundle"])
    if b.manifest["content_hash"] != h["content_hash"]:
        raise BundleError(f"log {str(p)!r} was written with bundle {h['content_hash']}, "
                          f"not {b.manifest['content_hash']}")
    ctl = make_controller(h["mode"], b.compile([f"{h['mode']}_init", f"{h['mode']}_tick"]), b.config, rate_hz=h["rate_hz"],
                          auto_contact=h.get("auto_contact", True),
                          initial_state=h.get("initial_state", "IDLE_WITH_OBJECT"))
    n, bad, maxd = 0, 0, 0.0
    for r in recs[1:]:
        if r.get("type") != "tick":
            continue
        cmd, _ = ctl.step(r["t"], _frame_from_json(r["frame"]), r["events"], r["lost"])
        d = float(np.max(np.abs(np.asarray(cmd["q"], float) - np.asarray(r["cmd"]["q"], float))))
        same = cmd["q"] == r["cmd"]["q"] and cmd["qdot"] == r["cmd"]["qdot"] and \
            cmd.get("gripper") == r["cmd"].get("gripper") and ctl.state == r["state"]
        bad += int(not same)
        maxd = max(maxd, d)
        n += 1
    return {"ticks": n, "mismatches": bad, "max_abs_diff": maxd, "equal": bad == 0 and n > 0}
