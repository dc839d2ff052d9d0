"""Adaptors to other RL frameworks; each needs its own extra (``pip install 'rlhab[benchmarl]'``)
and is imported by name, never by ``import rlhab``, so rlhab runs without them."""
