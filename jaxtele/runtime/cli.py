"""``jaxtele run`` (the real-time loop) and ``jaxtele replay-log`` (re-run a tick log)."""

from __future__ import annotations

import json

_EPILOG = """sources: synthetic | replay:FILE (.jsonl or .csv) | udp:[HOST:]PORT | openni
sinks:   mujoco (CPU simulation; viewer if a display exists) | udp:HOST:PORT | log:FILE
events:  r2h h2r release grasp fetch store put remove abort stop  (--event 2.5:r2h, or
         {"event": "r2h"} datagrams on --event-port / inside udp frames)
frame formats: see `python -c "import jaxtele.runtime.sources as s; help(s)"`"""


def _parse_event(spec: str):
    from jaxtele.errors import ConfigError

    t, sep, name = spec.partition(":")
    try:
        if not sep:
            raise ValueError
        return float(t), name
    except ValueError:
        raise ConfigError(f"--event {spec!r}: expected SECONDS:NAME, e.g. 2.5:r2h") from None


def _cmd_run(args) -> int:
    from jaxtele.runtime.loop import run

    events = [_parse_event(e) for e in args.event]
    viewer = {"auto": "auto", "on": True, "off": False}[args.viewer]
    sinks = args.sink if args.sink else ["mujoco"]
    st = run(args.bundle, args.source, sinks, mode=args.mode, rate_hz=args.rate,
             duration_s=args.duration, realtime=not args.virtual_clock, events=events,
             event_port=args.event_port, stats_path=args.json, seed=args.seed,
             auto_contact=not args.no_auto_contact, initial_state=args.initial_state,
             viewer=viewer, rt_priority=args.rt_priority)
    print(f"{st['mode']}: {st['ticks']} ticks at {st['rate_hz']:g} Hz ({st['end_reason']}), "
          f"latency p50 {st['p50_ms']:.3f} ms p99 {st['p99_ms']:.3f} ms max {st['max_ms']:.3f} ms, "
          f"misses {st['misses']}, held {st['held']}, compiles in loop {st['compiles_during_loop']}, "
          f"final state {st['final_state']}")
    return 0


def _cmd_replay_log(args) -> int:
    from jaxtele.errors import JaxteleError
    from jaxtele.runtime.loop import replay_log

    r = replay_log(args.log, args.bundle)
    print(f"replayed {r['ticks']} ticks: {r['mismatches']} mismatching commands "
          f"(max |dq| {r['max_abs_diff']:.3g} rad)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(r, fh, indent=1)
    if not r["equal"]:
        raise JaxteleError(f"log {args.log} does not replay to the same commands")
    return 0


def register(subparsers) -> None:
    import argparse

    p = subparsers.add_parser(
        "run", help="run an exported bundle in the real-time loop",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_EPILOG,
        description="Real-time loop over a bundle's compiled kernels: source -> watchdog -> "
                    "state machine / kernels -> jerk-limited (handover) or servo-rate "
                    "(avateering) interpolation -> sinks. Never traces or compiles JAX code "
                    "during the loop.")
    p.add_argument("--bundle", required=True, metavar="DIR")
    p.add_argument("--source", default="synthetic")
    p.add_argument("--sink", action="append", default=[], metavar="SINK",
                   help="repeatable; default: mujoco")
    p.add_argument("--mode", default="auto", choices=["auto", "avateering", "handover"])
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="loop rate (default: handover 100 Hz, avateering servo rate 125 Hz)")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--json", default=None, metavar="STATS", help="write run statistics here")
    p.add_argument("--event", action="append", default=[], metavar="T:NAME",
                   help="inject a state-machine event at T seconds (repeatable)")
    p.add_argument("--event-port", type=int, default=None, metavar="PORT",
                   help='UDP port for {"event": NAME} datagrams')
    p.add_argument("--seed", type=int, default=0, help="synthetic source seed")
    p.add_argument("--no-auto-contact", action="store_true",
                   help="handover: wait for release/grasp events instead of detecting contact")
    p.add_argument("--initial-state", default="IDLE_WITH_OBJECT",
                   choices=["IDLE_WITH_OBJECT", "IDLE_EMPTY"])
    p.add_argument("--viewer", default="auto", choices=["auto", "on", "off"])
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run the loop thread under SCHED_FIFO priority N (Linux, needs privilege)")
    p.add_argument("--virtual-clock", action="store_true",
                   help="do not sleep: tick as fast as possible on a virtual clock (tests, replay)")
    p.set_defaults(func=_cmd_run)

    q = subparsers.add_parser("replay-log", help="re-run a `jaxtele run` tick log and compare")
    q.add_argument("log", metavar="LOG")
    q.add_argument("--bundle", default=None, metavar="DIR",
                   help="bundle to use (default: the one named in the log header)")
    q.add_argument("--json", default=None, metavar="OUT")
    q.set_defaults(func=_cmd_replay_log)
