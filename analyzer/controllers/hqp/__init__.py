"""Hierarchical QP cascades (CasADi conic) and Kim 2019's continuous task transitions.

Modules: :mod:`.plan` (plans as data), :mod:`.transitions` (stacks and activations to
cascades, QP counts, endpoint proof and check), :mod:`.cascade` (level QPs, reference and
fused execution), :mod:`.solvers` (plugin registry), :mod:`.controller` (the controller).
"""

from analyzer.controllers.hqp.controller import HQPController

__all__ = ["HQPController"]
