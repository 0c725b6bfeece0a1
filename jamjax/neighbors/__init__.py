"""Which pairs of droplets to evaluate: pair-list sizes and the rebuild margin (``lists``),
host pair search (``cells``) and the device lists of the JAX backend (``device``, jax-md)."""

from .cells import periodic_pairs
from .lists import ListSpec, bucket, list_margin

__all__ = ["ListSpec", "bucket", "list_margin", "periodic_pairs"]
