"""Tuned-config schema and export bundles (issue 8).

Independent references: hashlib SHA-256 of the files on disk, hand-written unit tables from the
parameter names, the in-process jitted kernels (vs. the serialized artifacts), and the CLI's
observable behaviour (exit code, one line on stderr, nothing left on disk).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxtele.errors import BundleError, ConfigError
from jaxtele.export import (
    BUNDLE_SCHEMA,
    SCHEMA_VERSION,
    content_hash,
    default_config,
    export_bundle,
    load_bundle,
    load_config,
    validate_config,
)
from jaxtele.export.config import config_with_units

REPO = Path(__file__).resolve().parents[1]
# as `jaxtele run` does: execute kernels on the calling thread (must precede the CPU client)
jax.config.update("jax_cpu_enable_async_dispatch", False)


_SHARED: dict = {}


def shared_bundle_dir(tmp_path_factory) -> Path:
    """One bundle per test session (also used by test_runtime.py), exported through the CLI from a
    tuned-config file whose handover gains differ from the defaults."""
    d = tmp_path_factory.getbasetemp() / "shared_bundle"
    # compiled executables go to a per-session persistent XLA cache (subprocesses reuse it)
    os.environ["JAXTELE_XLA_CACHE"] = str(tmp_path_factory.getbasetemp() / "xla_cache")
    if not (d / "config.json").exists():
        from jaxtele.cli import main

        cfg = validate_config(default_config())
        cfg["name"] = "test-tuned"
        cfg["handover"]["K_pos"] = 4.0
        cfg["avateering"]["technique"] = "ONE_DOF"
        tuned = tmp_path_factory.getbasetemp() / "tuned.json"
        tuned.write_text(json.dumps(config_with_units(cfg)))
        assert main(["export", "--config", str(tuned), "--out", str(d)]) == 0
    return d


def shared_bundle(tmp_path_factory):
    """The loaded shared bundle (compiled kernels are cached on it)."""
    d = shared_bundle_dir(tmp_path_factory)
    if str(d) not in _SHARED:
        _SHARED[str(d)] = load_bundle(d)
    return _SHARED[str(d)]


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory):
    return shared_bundle_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    return shared_bundle(tmp_path_factory)


def _copy(bundle_dir, tmp_path, name="b"):
    dst = tmp_path / name
    shutil.copytree(bundle_dir, dst)
    return dst


def _rewrite(d: Path, edit, rehash=True):
    m = json.loads((d / "config.json").read_text())
    edit(m)
    if rehash:
        m["content_hash"] = content_hash(m)
    (d / "config.json").write_text(json.dumps(m))


# ----------------------------------------------------------------------------- config schema
def test_default_config_validates_with_units():
    raw = default_config()
    assert raw["schema_version"] == SCHEMA_VERSION == 1
    assert raw["handover"]["control_rate_hz"] == {"value": 100.0, "unit": "Hz"}
    cfg = validate_config(raw)
    # the self-describing form validates back to the same bare config
    assert validate_config(config_with_units(cfg)) == cfg
    # LWR4+ velocity limits of DESIGN.md: 110/110/128/128/204/184/184 deg/s
    np.testing.assert_allclose(np.degrees(cfg["handover"]["limits"]["vel_rad_s"]),
                               [110, 110, 128, 128, 204, 184, 184], rtol=1e-9)
    # agent parameter units follow the names' suffixes (hand-written table)
    want = {"radius_m": "m", "field_growth_1_s": "1/s", "turn_max_rad_s": "rad/s",
            "walk_gain_m_s_rad": "m/s/rad", "speed_threshold_m_s": "m/s", "release_hold_s": "s",
            "alpha_rad": "rad", "dot_threshold": "1"}
    units = {k: v["unit"] for k, v in raw["avateering"]["agent_params"].items()}
    for k, u in want.items():
        if k in units:
            assert units[k] == u, k


@pytest.mark.parametrize("edit, key", [
    (lambda c: c["handover"].__setitem__("K_pos", {"value": 5.0, "unit": "1/min"}), "handover.K_pos"),
    (lambda c: c["handover"]["dmp"].__setitem__("weights", [[0.0, 0.0]] * 20), "handover.dmp.weights"),
    (lambda c: c["handover"]["dmp"].__setitem__("sigma", 0.0), "handover.dmp.sigma"),
    (lambda c: c["handover"].__setitem__("q_rest_rad", [0, 0, 0, 3.0, 0, 0, 0]), "handover.q_rest_rad"),
    (lambda c: c["handover"]["limits"].__setitem__("vel_rad_s", [3.0] * 7), "handover.limits.vel_rad_s"),
    (lambda c: c["avateering"].__setitem__("technique", "THREE_DOF"), "avateering.technique"),
    (lambda c: c["avateering"].__setitem__("sensor_rate_hz", float("nan")), "avateering.sensor_rate_hz"),
    (lambda c: c["watchdog"].__setitem__("bogus", 1), "bogus"),
    (lambda c: c["handover"].__setitem__("delivery_quat_wxyz", [1, 1, 0, 0]), "handover.delivery_quat_wxyz"),
])
def test_config_errors_name_the_key(edit, key):
    c = default_config()
    edit(c)
    with pytest.raises(ConfigError) as ei:
        validate_config(c)
    msg = str(ei.value)
    assert key in msg and "\n" not in msg


def test_config_schema_version_and_files(tmp_path):
    c = default_config()
    c["schema_version"] = 2
    with pytest.raises(BundleError, match="schema_version 2"):
        validate_config(c)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 1,')
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_config(bad)
    # a partial config is completed from the defaults; bare values are accepted
    part = tmp_path / "part.json"
    part.write_text(json.dumps({"schema_version": 1, "avateering": {"technique": "ONE_DOF"},
                                "handover": {"K_pos": 3.0}}))
    cfg = load_config(part)
    assert cfg["avateering"]["technique"] == "ONE_DOF" and cfg["handover"]["K_pos"] == 3.0
    assert cfg["handover"]["dmp"] == validate_config(default_config())["handover"]["dmp"]


# ----------------------------------------------------------------------------- bundle format
def test_bundle_manifest_matches_files(bundle_dir):
    m = json.loads((bundle_dir / "config.json").read_text())
    assert m["format"] == "jaxtele-bundle" and m["schema_version"] == BUNDLE_SCHEMA
    assert m["versions"]["jax"] == jax.__version__
    names = {"avateering_init", "avateering_tick", "handover_init", "handover_tick"}
    assert set(m["kernels"]) == names
    for ent in m["kernels"].values():
        blob = (bundle_dir / ent["file"]).read_bytes()
        assert hashlib.sha256(blob).hexdigest() == ent["sha256"]
        assert ent["bytes"] == len(blob) and ent["platforms"] == ["cpu"]
    # the content hash is the SHA-256 of the canonical JSON of everything else
    body = {k: v for k, v in m.items() if k != "content_hash"}
    canon = json.dumps(body, sort_keys=True, separators=(",", ":")).encode()
    assert m["content_hash"] == "sha256:" + hashlib.sha256(canon).hexdigest()
    # tuned parameters carry units
    assert m["config"]["handover"]["K_pos"]["unit"] == "1/s"
    # documented shapes of the frames
    sig = {e["path"]: e["shape"] for e in m["kernels"]["avateering_tick"]["inputs"]}
    assert sig["[1]['skeleton']"] == [15, 3] and sig["[1]['confidence']"] == [15]
    assert sig["[1]['contact']"] == [2]
    sig = {e["path"]: e["shape"] for e in m["kernels"]["handover_tick"]["inputs"]}
    assert sig["[1]['target']"] == [3] and sig["[0]['q']"] == [7]
    # the tuned file's values were baked in; nothing else left next to the bundle (atomic rename)
    assert m["config"]["handover"]["K_pos"]["value"] == 4.0 and m["technique"] == "ONE_DOF"
    assert not [p.name for p in bundle_dir.parent.iterdir() if p.name.startswith(f".{bundle_dir.name}.")]


def _random_handover_inputs(rng, n, init, hp_lower, hp_upper):
    from jaxtele.kinematics import load_chain

    ch = load_chain("lwr4")
    lo, hi = np.asarray(ch.lower), np.asarray(ch.upper)
    out = []
    for i in range(n):
        q = rng.uniform(0.8 * lo, 0.8 * hi).astype(np.float32)
        st = {k: np.asarray(v) for k, v in init(q).items()}
        st["x"] = (st["x"] + rng.normal(0, 0.05, 3)).astype(np.float32)
        st["v"] = rng.normal(0, 0.3, 3).astype(np.float32)
        st["t"] = np.float32(rng.uniform(0, 2.0))
        st["s"] = np.float32(np.exp(-4.0 * st["t"]))
        st["goal"] = (st["x"] + rng.normal(0, 0.2, 3)).astype(np.float32)
        st["t_meas"] = np.float32(st["t"] - rng.uniform(0, 0.1)) if i % 4 else np.float32(-1.0)
        fr = {"target": (st["x"] + rng.normal(0, 0.3, 3)).astype(np.float32),
              "fresh": np.float32(i % 3 == 0)}
        if i % 97 == 5:
            fr["target"][1] = np.nan  # a NaN measurement must not reach the state
        out.append((st, fr))
    return out


def test_export_roundtrip_handover_1000(bundle):
    """Deserialized artifact == in-process jitted kernel, 1000 random states and frames."""
    from jaxtele.runtime import kernels as K

    hp = K.handover_params(bundle.config)
    ref_tick = jax.jit(lambda s, f: K.handover_tick(hp, s, f))
    ref_init = jax.jit(lambda q: K.handover_init(hp, q))
    ex = bundle.compile(["handover_init", "handover_tick"])
    rng = np.random.default_rng(8)
    inputs = _random_handover_inputs(rng, 1000, lambda q: ex["handover_init"](q), None, None)
    worst = 0.0
    for st, fr in inputs:
        a = jax.tree.map(np.asarray, ex["handover_tick"](st, fr))
        b = jax.tree.map(np.asarray, ref_tick(st, fr))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            assert np.all(np.isfinite(x))
            worst = max(worst, float(np.max(np.abs(x - y))))
    assert worst <= 1e-6, worst
    q = inputs[0][0]["q"]
    for x, y in zip(jax.tree.leaves(ex["handover_init"](q)), jax.tree.leaves(ref_init(q)), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _random_skeletons(rng, n):
    from jaxtele.runtime.sources import pose_skeleton

    out = []
    for i in range(n):
        qr, ql = rng.uniform([-0.5, 0.0, 0.0], [1.5, 1.3, 2.0], size=(2, 3))
        sk = pose_skeleton(qr, ql) + rng.normal(0, 5.0, (15, 3)).astype(np.float32)
        conf = rng.uniform(0.3, 1.0, 15).astype(np.float32)
        if i % 50 == 7:
            sk[5, 0] = np.nan
        out.append({"skeleton": sk.astype(np.float32), "confidence": conf,
                    "contact": (rng.uniform(size=2) > 0.7).astype(np.float32)})
    return out


@pytest.mark.slow
def test_export_roundtrip_avateering_1000(bundle):
    """Same for the avateering tick (compiling the agent twice takes minutes on 2 cores)."""
    from jaxtele.runtime import kernels as K

    ap = K.avateering_params(bundle.config)
    ref = jax.jit(lambda s, f: K.avateering_tick(ap, s, f))
    ex = bundle.compile(["avateering_init", "avateering_tick"])
    rng = np.random.default_rng(9)
    st_a = ex["avateering_init"](np.asarray(bundle.config["avateering"]["q_rest_rad"], np.float32))
    st_b = st_a
    worst = 0.0
    for fr in _random_skeletons(rng, 1000):
        st_a, ca, ia = ex["avateering_tick"](st_a, fr)
        st_b, cb, ib = ref(st_b, fr)
        worst = max(worst, float(np.max(np.abs(np.asarray(ca["q"]) - np.asarray(cb["q"])))))
        assert np.all(np.isfinite(np.asarray(ca["q"])))
    assert worst <= 1e-5, worst


# ----------------------------------------------------------------------------- validation
def _flip_byte(p: Path):
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))


@pytest.mark.parametrize("damage, match", [
    (lambda d: _flip_byte(d / "handover_tick.jaxexport"), "corrupt \\(sha256 mismatch\\)"),
    (lambda d: (d / "avateering_init.jaxexport").unlink(), "is missing"),
    (lambda d: _rewrite(d, lambda m: m["config"]["handover"].__setitem__("K_pos", 9.0), rehash=False),
     "content hash mismatch"),
    (lambda d: _rewrite(d, lambda m: m.__setitem__("schema_version", 2)), "schema version 2"),
    (lambda d: _rewrite(d, lambda m: m["versions"].__setitem__("jax", "99.0.0")), "newer than"),
    (lambda d: _rewrite(d, lambda m: m["kernels"]["handover_tick"]["inputs"][0].__setitem__(
        "shape", [4, 4])), "input signature"),
    (lambda d: _rewrite(d, lambda m: m["config"]["handover"]["dmp"].__setitem__("sigma", -1.0)),
     "embedded config invalid"),
    (lambda d: (d / "config.json").write_text("{not json"), "not valid JSON"),
    (lambda d: (d / "config.json").unlink(), "no config.json"),
])
def test_load_bundle_rejects(bundle_dir, tmp_path, damage, match):
    d = _copy(bundle_dir, tmp_path)
    damage(d)
    with pytest.raises(BundleError, match=match) as ei:
        load_bundle(d)
    assert "\n" not in str(ei.value)


def test_export_is_atomic(bundle_dir, tmp_path, monkeypatch):
    # an existing folder is refused and left untouched
    d = _copy(bundle_dir, tmp_path)
    before = sorted(p.name for p in d.iterdir())
    with pytest.raises(BundleError, match="exists"):
        export_bundle(d)
    assert sorted(p.name for p in d.iterdir()) == before
    # a failure mid-way leaves nothing behind
    calls = {"n": 0}
    real = jax.export.export

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("disk full")
        return real(*a, **k)

    monkeypatch.setattr(jax.export, "export", flaky)
    out = tmp_path / "new"
    with pytest.raises(RuntimeError):
        export_bundle(out)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]


def _cli(*args, cwd=None):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("JAXTELE_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "jaxtele.cli", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=300)


def test_cli_errors_are_one_line(bundle_dir, tmp_path, capsys):
    """Corrupted bundle / other schema version: exit 2, one stderr line, no traceback, no files
    (the corrupted one in a fresh process through the installed entry point)."""
    from jaxtele.cli import main

    bad = _copy(bundle_dir, tmp_path, "corrupt")
    _flip_byte(bad / "avateering_tick.jaxexport")
    old = _copy(bundle_dir, tmp_path, "old")
    _rewrite(old, lambda m: m.__setitem__("schema_version", 0))
    stats = tmp_path / "stats.json"
    log = tmp_path / "run.jsonl"
    r = _cli("run", "--bundle", str(bad), "--duration", "1", "--json", str(stats),
             "--sink", f"log:{log}")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "sha256 mismatch" in lines[0]
    rc = main(["run", "--bundle", str(old), "--duration", "1", "--json", str(stats),
               "--sink", f"log:{log}"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "schema version 0" in lines[0]
    assert not stats.exists() and not log.exists()


def test_cli_export_check_and_errors(bundle_dir, tmp_path, capsys):
    from jaxtele.cli import main

    assert main(["export", "--check", str(bundle_dir)]) == 0
    assert "ok" in capsys.readouterr().out
    assert main(["export", "--config", str(tmp_path / "missing.json"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
    assert not (tmp_path / "x").exists()
