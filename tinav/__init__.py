"""tinav."""
