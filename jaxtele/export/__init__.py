"""jaxtele.export (under construction)."""
