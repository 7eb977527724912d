"""The runs layer: episodes, the backends that run them, evaluation and the oracle.

The episode loop, the backends that run batches (this process, worker processes, Ray), the
headless evaluation of a gating policy and the selection oracle. Everything that simulates
episodes for a caller goes through here.
"""
