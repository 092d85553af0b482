"""Throughput benchmark of the training loop: ``python -m bench`` (``make bench``).

``bench.throughput`` times each variant's loop, ``bench.floor`` its compute floor,
``bench.concurrency`` trials side by side under Ray Tune, ``bench.report`` writes the
tables.
"""
