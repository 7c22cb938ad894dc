"""The operator's dashboard (Flask)."""
