"""Outputs of the real-time loop: a CPU MuJoCo simulation, UDP joint commands, a tick log.

Every sink has ``write(rec)`` (one tick record, see :mod:`jaxtele.runtime.loop`), ``close(stats)``
and ``abort()`` (used when the run fails before it starts: nothing is left half-written).

* ``mujoco`` — the robot's MJCF stepped on the CPU: the command drives the position actuators
  (``period / timestep`` physics steps per tick). Headless by default; with ``viewer=True`` (or
  ``"auto"`` and a ``$DISPLAY``) MuJoCo's passive viewer shows it.
* ``udp:HOST:PORT`` — one JSON datagram per tick:
  ``{"k", "t", "state", "names": [joint names], "q": [...], "qdot": [...], "gripper"}``.
* ``log:FILE`` — JSON Lines: a ``{"type": "header", ...}`` line, one ``{"type": "tick", ...}``
  line per tick (inputs actually used, held reason, events, state, command, authority/info,
  latency), and a final ``{"type": "stats", ...}`` line. Written to ``FILE.partial`` and renamed
  to ``FILE`` when the run ends (also on Ctrl-C); :func:`jaxtele.runtime.replay_log` re-runs it.
"""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import numpy as np

from jaxtele.errors import ConfigError, SourceError


class Sink:
    def write(self, rec: dict) -> None:
        raise NotImplementedError

    def close(self, stats: dict | None = None) -> None:  # noqa: B027 - optional hook
        pass

    def abort(self) -> None:
        self.close(None)


_ACTUATORS = {
    "darwin": ["a_shoulder_r", "a_high_arm_r", "a_low_arm_r",
               "a_shoulder_l", "a_high_arm_l", "a_low_arm_l"],
    "lwr4": [f"a_joint_{i}" for i in range(1, 8)],
}
JOINT_NAMES = {
    "darwin": ["j_shoulder_r", "j_high_arm_r", "j_low_arm_r", "j_shoulder_l", "j_high_arm_l", "j_low_arm_l"],
    "lwr4": [f"lwr_joint_{i}" for i in range(1, 8)],
}


class MujocoSink(Sink):
    """Step the robot's MuJoCo model with the commanded joint positions."""

    def __init__(self, robot: str, period_s: float, q0, *, viewer="auto"):
        import mujoco

        from jaxtele.robots import model_path

        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_path(str(model_path(robot)))
        self.data = mujoco.MjData(self.model)
        self.robot = robot
        self.act = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in _ACTUATORS[robot]]
        jids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES[robot]]
        self.qadr = np.array([self.model.jnt_qposadr[j] for j in jids])
        self.fingers = []
        if robot == "lwr4":
            self.fingers = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, n)
                            for n in ("a_finger_a", "a_finger_b")]
        q0 = np.asarray(q0, float).reshape(-1)
        self.data.qpos[self.qadr] = q0
        self.data.ctrl[self.act] = q0
        mujoco.mj_forward(self.model, self.data)
        self.n_sub = max(1, int(round(period_s / self.model.opt.timestep)))
        self.max_track_err = 0.0
        self.viewer = None
        want = viewer is True or (viewer == "auto" and bool(os.environ.get("DISPLAY")))
        if want:  # pragma: no cover - needs a display
            try:
                import mujoco.viewer
                self.viewer = mujoco.viewer.launch_passive(self.model, self.data)
            except Exception:
                self.viewer = None

    def write(self, rec):
        q = np.asarray(rec["cmd"]["q"], float).reshape(-1)
        self.data.ctrl[self.act] = q
        if self.fingers:
            closed = float(rec["cmd"].get("gripper", 1.0))
            self.data.ctrl[self.fingers] = 0.0 if closed > 0.5 else 0.03
        for _ in range(self.n_sub):
            self._mj.mj_step(self.model, self.data)
        err = float(np.max(np.abs(self.data.qpos[self.qadr] - q)))
        self.max_track_err = max(self.max_track_err, err)
        if self.viewer is not None:  # pragma: no cover
            self.viewer.sync()

    def close(self, stats=None):
        if self.viewer is not None:  # pragma: no cover
            self.viewer.close()
            self.viewer = None


class UdpSink(Sink):
    """Send each tick's joint command as a JSON datagram to ``HOST:PORT``."""

    def __init__(self, spec: str, robot: str):
        from jaxtele.runtime.sources import parse_hostport

        try:
            self.addr = parse_hostport(spec, "udp sink", need_host=True)
        except SourceError as e:
            raise ConfigError(str(e)) from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.names = JOINT_NAMES[robot]
        self.send_errors = 0

    def write(self, rec):
        c = rec["cmd"]
        msg = {"k": rec["k"], "t": rec["t"], "state": rec["state"], "names": self.names,
               "q": np.asarray(c["q"]).reshape(-1).tolist(),
               "qdot": np.asarray(c.get("qdot", np.zeros(len(self.names)))).reshape(-1).tolist(),
               "gripper": c.get("gripper")}
        try:
            self.sock.sendto(json.dumps(msg).encode(), self.addr)
        except OSError:
            self.send_errors += 1

    def close(self, stats=None):
        self.sock.close()


class LogSink(Sink):
    """JSON Lines log of every tick, finalised atomically (``FILE.partial`` -> ``FILE``)."""

    def __init__(self, path, header: dict):
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise ConfigError(f"log file {str(self.path)!r}: folder does not exist")
        self.tmp = self.path.with_name(self.path.name + ".partial")
        self.fh = open(self.tmp, "w", buffering=1 << 16)
        self.fh.write(json.dumps(dict(header, type="header")) + "\n")

    def write(self, rec):
        self.fh.write(json.dumps(rec, separators=(",", ":")) + "\n")

    def close(self, stats=None):
        if self.fh is None:
            return
        if stats is not None:
            self.fh.write(json.dumps({"type": "stats", **stats}) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.fh.close()
        self.fh = None
        os.replace(self.tmp, self.path)

    def abort(self):
        if self.fh is not None:
            self.fh.close()
            self.fh = None
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass
