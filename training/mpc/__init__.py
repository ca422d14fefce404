"""The differentiable Koopman-eNMPC policy (SPEC section 6): the condensed QP and its batched solvers."""
from .problem import CondensedQP, MPCConfig, condense, dense

__all__ = ["CondensedQP", "MPCConfig", "condense", "dense"]
