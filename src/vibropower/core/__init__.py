"""Layer 1, core: errors, conventions, the frequency grid, DOF labels, memory limits and
the :class:`~vibropower.core.substructure.Substructure` matrix type.

Imports nothing else of vibropower; every other layer stands on it.  The layers, lowest
first: core, models, systems, solvers, audit, io, studies, design, app
(docs/architecture.md).
"""
