"""An equivalent flexible foundation: one footing DOF per sleeper on a spring–dashpot.

The footing ``i`` (part ``footings``, vertical displacement, positive down) carries the ballast
of sleeper ``i`` and rests on a spring ``k_i`` and dashpot ``c_i`` (group ``foundation``) whose
lower tip is DOF ``i`` of an external part ``soil``, held at rest when that part is absent: the
force through them, ``k_i x_i + c_i v_i``, is the force the footing transmits to the soil.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .system import Part, SpringDamper, System, Tip


def add_equivalent_foundation(system: System, stiffness, damping, mass, sleeper_x) -> None:
    """Footings of ``mass`` [kg] at ``sleeper_x`` [m] on ``stiffness`` [N/m], ``damping``
    [N s/m] (arrays, one per sleeper) to the external ``soil`` part."""
    k, c, m = (np.asarray(a, float) for a in (stiffness, damping, mass))
    n = len(k)
    zero = sp.csr_matrix((n, n))
    system.add_part(Part("footings", [f"footing{i}" for i in range(n)], sp.diags(m).tocsr(),
                         zero, zero, np.zeros(n), np.asarray(sleeper_x, float) + 3e-9))
    for i in range(n):
        system.springs.append(SpringDamper("foundation", i, Tip("footings", (i,), (1.0,)),
                                           Tip("soil", (i,), (1.0,)), k[i], c[i]))
