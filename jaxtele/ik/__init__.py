"""jaxtele.ik (under construction)."""
