"""Model: reward types (linear over features; networks) that score trajectory batches and save themselves."""
