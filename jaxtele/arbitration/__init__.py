"""jaxtele.arbitration (under construction)."""
