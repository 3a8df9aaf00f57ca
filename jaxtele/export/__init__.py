"""Export bundles: tuned config (schema, validation) + serialized ``jax.export`` kernels."""

from jaxtele.export.bundle import BUNDLE_SCHEMA, Bundle, content_hash, export_bundle, load_bundle
from jaxtele.export.config import (
    SCHEMA_VERSION,
    TECHNIQUES,
    default_config,
    load_config,
    validate_config,
)

__all__ = ["BUNDLE_SCHEMA", "Bundle", "SCHEMA_VERSION", "TECHNIQUES", "content_hash",
           "default_config", "export_bundle", "load_bundle", "load_config", "validate_config"]
