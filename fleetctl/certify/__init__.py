"""From "the theorem fails" to "here is a mission that is certified": ``fleetctl check --fix``,
and the mission lint.

For a mission whose theorem fails (:func:`fleetctl.theory.check_mission`), :func:`suggest`
finds, for each parameter a user controls (:data:`PARAMS`), the *nearest* value that makes the
whole theorem hold, by searching on the very check code: every candidate value is written into a
copy of the mission (``Mission.with_overrides``), the copy is evaluated exactly as
``fleetctl check`` evaluates a mission (:func:`certify`: the same seeded draw, the same redraws
when the mission asks for ``resample_until_valid``) and only the verdict is used. No condition is
re-implemented here.

Modules:

* :mod:`.params` — the parameters per law, what each moves, whether the conditions are monotone;
* :mod:`.evaluate` — :func:`certify` and the per-parameter evaluation cache;
* :mod:`.search` — grid, bisection, safe rounding, tightness (:func:`search`);
* :mod:`.repair` — several parameters at once (``--fix A,B``, :func:`repair`);
* :mod:`.suggest` — the list ``check`` prints, the one ``run`` offers (:func:`fix_command`),
  ``--pairs``;
* :mod:`.yamlfix` — the repaired file (:func:`write_fixed`, ruamel.yaml round trip);
* :mod:`.boundary` — where a swept parameter crosses the certification boundary (``sweep``);
* :mod:`.lint` — failure modes the theorems do not name (:func:`lint_mission`).

Layer (pyproject ``[tool.importlinter]``, docs/DESIGN.md): its own, above ``sim``, ``mission``
(it loads, draws and overrides missions) and ``theory`` (whose verdicts it searches), below
``runtime``, ``campaign`` and ``cli``, which use it.
"""

from fleetctl.certify.boundary import Boundary, certified_boundary, holds_at
from fleetctl.certify.evaluate import certify, reference_state, transform_state
from fleetctl.certify.lint import lint_mission
from fleetctl.certify.params import PARAMS, free_params
from fleetctl.certify.repair import Repair, repair
from fleetctl.certify.search import Suggestion, search
from fleetctl.certify.suggest import fix_command, preferred, refusal_hint, suggest
from fleetctl.certify.yamlfix import write_fixed

__all__ = ["PARAMS", "Boundary", "Repair", "Suggestion", "certified_boundary", "certify", "fix_command",
           "free_params", "holds_at", "lint_mission", "preferred", "reference_state", "refusal_hint", "repair",
           "search", "suggest", "transform_state", "write_fixed"]
