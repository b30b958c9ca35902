"""The standing adversarial corpus: hostile and careless input, one file per area (see corpus.py)."""
