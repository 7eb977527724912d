"""The policy layer: features, the gating network and the learners that update it.

The stimulus features, the gating network over the primitives with its REPS update, and the
other learners (REINFORCE, eNAC, Thompson sampling, LinUCB) behind one interface.
"""
