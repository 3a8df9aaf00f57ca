"""jaxtele.retarget (under construction)."""
