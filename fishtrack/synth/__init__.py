"""Synthetic top-view videos of a swimming fish with exact ground truth."""
