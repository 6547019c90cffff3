"""Data: demonstrations (NID / ID rules, splits) extracted from scenarios."""
