"""jaxtele.runtime (under construction)."""
