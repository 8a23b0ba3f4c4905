"""Chain solvers: progressive EMM (section 4), progressive EIM (section 5), direct.

EIM is EMM on the dual chain (:mod:`.eim`); both run the one step of :mod:`.step`.
Settings: :data:`OPTIONS` (validated) and :func:`options` (a block's settings).
"""

from __future__ import annotations

from ..core import providers
from .assembly_direct import solve_direct
from .eim import solve_eim
from .emm import solve_emm
from .settings import BACKENDS, OPTIONS, options

__all__ = ["solve_chain", "solve_emm", "solve_eim", "solve_direct", "METHODS", "OPTIONS",
           "options", "BACKENDS"]

#: The audited chain solve (:func:`vibropower.engine.chain.solve_chain`, which sits
#: above the solvers and the audit and fills this slot when imported).
solve_chain = providers.solve_chain

METHODS = ("auto", "progressive", "emm", "eim", "direct")
