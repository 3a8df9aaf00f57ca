"""Export bundles: a tuned config plus serialized ``jax.export`` artifacts of the real-time kernels.

A bundle is a folder::

    DIR/config.json              manifest: tuned config (with units), versions, kernel signatures,
                                 per-file sha256 and a content hash over all of it
    DIR/avateering_init.jaxexport    serialized jax.export.Exported (StableHLO + calling convention)
    DIR/avateering_tick.jaxexport
    DIR/handover_init.jaxexport
    DIR/handover_tick.jaxexport

``config.json`` keys: ``format`` ("jaxtele-bundle"), ``schema_version`` (:data:`BUNDLE_SCHEMA`),
``created_utc``, ``versions`` (jaxtele, jax, jaxlib, python, calling convention), ``robot``,
``technique``, ``config`` (the validated tuned config in ``{"value", "unit"}`` form),
``implementation`` (which module implemented each stage), ``kernels`` (per kernel: ``file``,
``sha256``, ``bytes``, ``platforms``, ``inputs``/``outputs`` as lists of
``{"path", "shape", "dtype"}``), and ``content_hash`` = ``"sha256:"`` + SHA-256 of the canonical
JSON (sorted keys, no spaces) of every other key. Because each kernel entry carries its file's
SHA-256, the content hash seals the artifacts too.

:func:`export_bundle` writes into a temporary sibling folder and renames it into place, so a
failed export leaves nothing behind. :func:`load_bundle` checks, in order: the folder and
``config.json`` exist and parse, format and schema version, the content hash, the jax version and
calling convention, each artifact's presence and SHA-256, that it deserializes, its platform,
and that its input/output shapes equal the manifest's; the first failure raises
:class:`~jaxtele.errors.BundleError` with one line naming what is wrong.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform as _platform
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from jaxtele._xla_cache import enable_compile_cache as _enable_xla_cache
from jaxtele.errors import BundleError, ConfigError

BUNDLE_SCHEMA = 1
FORMAT = "jaxtele-bundle"
KERNEL_NAMES = ("avateering_init", "avateering_tick", "handover_init", "handover_tick")
_EXT = ".jaxexport"
#: process-wide cache: (artifact sha256, backend) -> compiled executable (same bytes, same code)
_EXECUTABLES: dict = {}


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()


def content_hash(manifest: dict) -> str:
    """``"sha256:<hex>"`` of the canonical JSON of ``manifest`` without its ``content_hash``."""
    body = {k: v for k, v in manifest.items() if k != "content_hash"}
    return "sha256:" + hashlib.sha256(_canonical(body)).hexdigest()


def _signature(tree) -> list[dict]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    out = []
    for path, leaf in leaves:
        a = leaf if hasattr(leaf, "shape") and hasattr(leaf, "dtype") else np.asarray(leaf)
        out.append({"path": jax.tree_util.keystr(path), "shape": list(a.shape),
                    "dtype": str(np.dtype(a.dtype))})
    return out


def _versions() -> dict[str, Any]:
    import jaxlib

    import jaxtele

    return {"jaxtele": jaxtele.__version__, "jax": jax.__version__,
            "jaxlib": getattr(jaxlib, "__version__", "unknown"),
            "python": _platform.python_version()}


def _version_tuple(v: str) -> tuple[int, ...]:
    out = []
    for part in v.split(".")[:3]:
        digits = "".join(ch for ch in part if ch.isdigit())
        out.append(int(digits) if digits else 0)
    return tuple(out)


def _resolve_config(config) -> dict:
    from jaxtele.export.config import default_config, load_config, validate_config

    if config is None:
        return validate_config(default_config())
    if isinstance(config, (str, os.PathLike)):
        return load_config(config)
    if isinstance(config, dict):
        return validate_config(config)
    raise ConfigError(f"config: expected None, a path or a dict, got {type(config).__name__}")


def export_bundle(out_dir, config=None, *, overwrite: bool = False) -> Path:
    """Export the real-time kernels of a tuned config to the bundle folder ``out_dir``.

    Args:
      out_dir: destination folder (must not exist unless ``overwrite``).
      config: ``None`` (embedded default), a path to a tuned-config JSON, or a config dict.
      overwrite: replace an existing bundle folder (atomically: the old one is removed only
        after the new one is complete).

    Returns the bundle path. Nothing is written at ``out_dir`` unless the export succeeds.

    >>> import tempfile, os
    >>> d = export_bundle(os.path.join(tempfile.mkdtemp(), "b"))   # doctest: +SKIP
    """
    from jaxtele.export.config import config_with_units
    from jaxtele.runtime.kernels import implementation_report, kernel_defs

    cfg = _resolve_config(config)
    out = Path(out_dir)
    if out.exists() and not overwrite:
        raise BundleError(f"output folder {str(out)!r} exists (pass --overwrite to replace it)")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise BundleError(f"output folder's parent {str(parent)!r} does not exist")
    defs = kernel_defs(cfg)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    try:
        kernels: dict[str, Any] = {}
        for name in KERNEL_NAMES:
            kd = defs[name]
            specs = jax.tree.map(lambda a: jax.ShapeDtypeStruct(np.shape(a), np.asarray(a).dtype),
                                 kd.example_args)
            exp = jax.export.export(jax.jit(kd.fn), platforms=("cpu",))(*specs)
            blob = exp.serialize()
            fname = name + _EXT
            (tmp / fname).write_bytes(bytes(blob))
            outs = jax.eval_shape(kd.fn, *specs)
            kernels[name] = {
                "file": fname, "sha256": hashlib.sha256(bytes(blob)).hexdigest(), "bytes": len(blob),
                "platforms": list(exp.platforms), "args": list(kd.arg_names),
                "inputs": _signature(specs), "outputs": _signature(outs),
                "calling_convention_version": int(exp.calling_convention_version),
            }
        versions = _versions()
        versions["calling_convention"] = max(k["calling_convention_version"] for k in kernels.values())
        manifest = {
            "format": FORMAT,
            "schema_version": BUNDLE_SCHEMA,
            "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "versions": versions,
            "robot": cfg["robot"],
            "technique": cfg["avateering"]["technique"],
            "config": config_with_units(cfg),
            "implementation": implementation_report(),
            "kernels": kernels,
        }
        manifest["content_hash"] = content_hash(manifest)
        with open(tmp / "config.json", "w") as fh:
            json.dump(manifest, fh, indent=1, sort_keys=True)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        if out.exists():  # overwrite: swap in, then drop the old one
            trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.rename(out, trash / "b")
            os.rename(tmp, out)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


# ----------------------------------------------------------------------------- loading
@dataclass
class Bundle:
    """A loaded, validated bundle.

    Attributes:
      path: the bundle folder.
      manifest: the parsed ``config.json``.
      config: the validated tuned config (bare values).
      exported: kernel name -> deserialized :class:`jax.export.Exported`.
    """

    path: Path
    manifest: dict
    config: dict
    exported: dict[str, Any]
    _compiled: dict[str, Callable] = field(default_factory=dict, repr=False)

    def example_args(self, name: str) -> tuple:
        """Zero inputs of kernel ``name`` with the exported structure, shapes and dtypes."""
        exp = self.exported[name]
        leaves = [np.zeros(a.shape, a.dtype) for a in exp.in_avals]
        args, kwargs = jax.tree_util.tree_unflatten(exp.in_tree, leaves)
        return tuple(args)

    def compile(self, names=None) -> dict[str, Callable]:
        """Compile kernels once (``jax.jit(exported.call).lower(...).compile()``).

        Args:
          names: kernel names (default: all). Already compiled kernels are reused.

        Returns name -> XLA executable for ``names``; calling one never traces or compiles.
        Executables are cached per process (by artifact SHA-256) and on disk
        (:func:`enable_compile_cache`).
        """
        names = tuple(self.exported) if names is None else tuple(names)
        enable_compile_cache()
        for name in names:
            if name not in self.exported:
                raise BundleError(f"bundle {str(self.path)!r} has no kernel {name!r}")
            if name not in self._compiled:
                key = (self.manifest["kernels"][name]["sha256"], jax.default_backend())
                if key not in _EXECUTABLES:
                    exp = self.exported[name]
                    _EXECUTABLES[key] = jax.jit(exp.call).lower(*self.example_args(name)).compile()
                self._compiled[name] = _EXECUTABLES[key]
        return {n: self._compiled[n] for n in names}

    def kernel(self, name: str) -> Callable:
        """The compiled kernel ``name`` (compiling all kernels on first use)."""
        if name not in self.exported:
            raise BundleError(f"bundle {str(self.path)!r} has no kernel {name!r}")
        return self.compile([name])[name]


def enable_compile_cache() -> str | None:
    """Persistent XLA cache for bundle executables (see :func:`jaxtele._xla_cache.enable_compile_cache`).

    A robot restart then loads the compiled kernels in about a second instead of compiling
    them again (tens of seconds on a small CPU). Returns the cache dir or None.
    """
    return _enable_xla_cache(min_compile_time_s=1.0)


def _err(path: Path, msg: str):
    raise BundleError(f"bundle {str(path)!r}: {msg}")


def load_bundle(path) -> Bundle:
    """Load and validate a bundle folder; raise :class:`BundleError` naming the first problem."""
    from jaxtele.export.config import validate_config

    p = Path(path)
    if not p.is_dir():
        raise BundleError(f"bundle {str(p)!r} does not exist or is not a folder")
    cj = p / "config.json"
    if not cj.is_file():
        _err(p, "no config.json (not a jaxtele bundle)")
    try:
        manifest = json.loads(cj.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        _err(p, f"config.json is corrupt (not valid JSON: {getattr(e, 'msg', e)})")
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        _err(p, f"config.json is not a jaxtele bundle manifest (format != {FORMAT!r})")
    sv = manifest.get("schema_version")
    if sv != BUNDLE_SCHEMA:
        _err(p, f"bundle schema version {sv!r} is not supported (this jaxtele reads schema "
                f"{BUNDLE_SCHEMA}); re-export it with this version")
    if manifest.get("content_hash") != content_hash(manifest):
        _err(p, "content hash mismatch: config.json was modified after export")
    vers = manifest.get("versions", {})
    bj = str(vers.get("jax", "0"))
    if _version_tuple(bj) > _version_tuple(jax.__version__):
        _err(p, f"exported with jax {bj}, newer than the installed jax {jax.__version__}")
    cc = vers.get("calling_convention")
    lo = jax.export.minimum_supported_calling_convention_version
    hi = jax.export.maximum_supported_calling_convention_version
    if not isinstance(cc, int) or not lo <= cc <= hi:
        _err(p, f"calling convention {cc!r} not supported by jax {jax.__version__} ({lo}..{hi})")
    try:
        cfg = validate_config(manifest.get("config"))
    except (ConfigError, BundleError) as e:
        _err(p, f"embedded config invalid: {e}")
    kernels = manifest.get("kernels")
    if not isinstance(kernels, dict):
        _err(p, "config.json has no 'kernels' table")
    missing = [k for k in KERNEL_NAMES if k not in kernels]
    if missing:
        _err(p, f"kernel {missing[0]!r} missing from the manifest")
    backend = jax.default_backend()
    exported = {}
    for name in KERNEL_NAMES:
        ent = kernels[name]
        f = p / str(ent.get("file", ""))
        if not f.is_file():
            _err(p, f"kernel file {ent.get('file')!r} is missing")
        blob = f.read_bytes()
        if hashlib.sha256(blob).hexdigest() != ent.get("sha256"):
            _err(p, f"kernel file {f.name!r} is corrupt (sha256 mismatch)")
        try:
            exp = jax.export.deserialize(bytearray(blob))
        except Exception as e:  # flatbuffer / version errors from jax
            _err(p, f"kernel file {f.name!r} cannot be deserialized ({type(e).__name__})")
        if backend not in exp.platforms:
            _err(p, f"kernel {name!r} was exported for {list(exp.platforms)}, "
                    f"this process runs on {backend!r}")
        args_tree, _ = jax.tree_util.tree_unflatten(exp.in_tree, list(exp.in_avals))
        if _signature(tuple(args_tree)) != ent.get("inputs"):
            _err(p, f"kernel {name!r}: exported input signature differs from the manifest's")
        outs_tree = jax.tree_util.tree_unflatten(exp.out_tree, list(exp.out_avals))
        if _signature(outs_tree) != ent.get("outputs"):
            _err(p, f"kernel {name!r}: exported output signature differs from the manifest's")
        exported[name] = exp
    return Bundle(path=p, manifest=manifest, config=cfg, exported=exported)
