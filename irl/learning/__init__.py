"""Learning: the arrays every method trains on (sample features, re-distribution), SMIRL, known-reward recovery."""
