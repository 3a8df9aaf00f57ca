"""``jaxtele export``: write a bundle (tuned config + serialized kernels), or check one."""

from __future__ import annotations


def _cmd_export(args) -> int:
    from jaxtele.errors import ConfigError
    from jaxtele.export.bundle import export_bundle, load_bundle

    if args.check:
        b = load_bundle(args.check)
        ks = b.manifest["kernels"]
        print(f"bundle {b.path}: ok, schema {b.manifest['schema_version']}, "
              f"{b.manifest['content_hash']}, kernels {', '.join(sorted(ks))}")
        return 0
    if not args.out:
        raise ConfigError("export: --out DIR is required (or --check DIR)")
    out = export_bundle(args.out, args.config, overwrite=args.overwrite)
    b = load_bundle(out)
    print(f"wrote bundle {out} ({b.manifest['content_hash']}, technique "
          f"{b.manifest['technique']}, {len(b.manifest['kernels'])} kernels)")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="export tuned kernels + config to a bundle folder",
        description="Serialize the real-time kernels (avateering tick, handover tick and their "
                    "inits) of a tuned config with jax.export into a bundle folder: config.json "
                    "(parameters with units, versions, content hash) + *.jaxexport artifacts. "
                    "The folder is written atomically.")
    p.add_argument("--config", metavar="TUNED.json", default=None,
                   help="tuned config (schema in jaxtele.export.config); default: embedded defaults")
    p.add_argument("--out", metavar="DIR", help="bundle folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bundle folder")
    p.add_argument("--check", metavar="DIR", help="validate an existing bundle and exit")
    p.set_defaults(func=_cmd_export)
