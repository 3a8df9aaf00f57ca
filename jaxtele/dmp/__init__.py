"""jaxtele.dmp (under construction)."""
