"""The agents: encoders, waypoint predictor, policies (CMA, BG-CMA, Graph-CMA)."""
