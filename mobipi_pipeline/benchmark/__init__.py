"""The mobilization benchmark: placement methods, mobile episodes, reports."""
