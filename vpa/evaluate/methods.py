"""Method names of an evaluation and the table rows (labels) executions belong to.

Methods ``vpa eval --methods`` accepts (comma-separated; a batch-RL name keeps its commas):

- ``vpa``: the VPA loop, the plan autoselected (``select = auto``);
- ``vpa:hand``: hand-selected: every one of N candidate plans executed (``select = index:K``,
  K < N) and the best by the true outcome kept (the paper's "hand-selected" plan);
- ``vpa:first``: the VPA loop on the first candidate plan;
- ``vpa+final``, ``vpa+final:hand``, ``vpa+final:first``: the same, then the steps left after
  the plan act toward the real goal image (``ActConfig.final_approach``; not in the paper);
- ``vpa+PLANNER[+final][:hand|:first]``: a VPA method with another planner than the paper's
  (``vpa+graph``, ``vpa+graph+final``, ``vpa+astar:hand``; planners in
  :data:`vpa.plan.planner.PLANNERS`; ``graph`` and ``graph-frames`` are ours);
- ``best``: the best configuration measured, :data:`BEST` (``vpa+graph+final``);
- ``inverse-only``: the inverse model on the goal image, no plan (the paper's baseline);
- ``batch-rl:STATE,REWARD,COUNT``: fitted Q-iteration (:mod:`vpa.baselines.batch_rl`), e.g.
  ``batch-rl:positions,real-r,2k``; ``batch-rl`` alone is the six rows of Table I.

A row's label is read back from each episode (:func:`outcome_label`): the logged method, the
selection rule, the planner when it is not the domain's default (``vpa+astar``), and the final
approach (``vpa+final``, ``vpa+astar+final:hand``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

from vpa.errors import SpecError

VPA = "vpa"
VPA_HAND = "vpa:hand"
VPA_FIRST = "vpa:first"
FINAL = "final"
"""The label part of the final approach: ``vpa+final``, ``vpa+final:hand``."""
INVERSE_ONLY = "inverse-only"
BATCH_RL = "batch-rl"
PLAIN_METHODS = (VPA, VPA_HAND, VPA_FIRST, INVERSE_ONLY)

BEST = "vpa+graph+final"
"""The best configuration measured: a graph plan (ours), tracked from G's images where the
tracker was trained on them (``ActConfig.reconstruct_observation`` auto), then the final
approach; also named ``best``."""
BEST_ALIAS = "best"

_RL_PART = re.compile(r"^(positions|image|real-r|embedded-r|all|\d+k?)$")


@dataclass(frozen=True)
class Method:
    """One method of an evaluation.

    Attributes:
        name: the canonical name (also the row label of its executions).
        kind: ``vpa``, ``inverse-only`` or ``batch-rl``.
        select: for ``vpa``: ``auto``, ``first`` or ``hand``; '' otherwise.
        final: for ``vpa``: act toward the real goal image once the plan is tracked.
        planner: for ``vpa``: the planner ('': the paper's for the domain,
            :attr:`vpa.domains.DomainProfile.paper_planner`).
    """

    name: str
    kind: str
    select: str = ""
    final: bool = False
    planner: str = ""

    @property
    def is_batch_rl(self) -> bool:
        """A batch-RL variant."""
        return self.kind == BATCH_RL


def split_methods(text: str) -> list[str]:
    """Split a comma-separated method list, keeping each batch-RL name's parts together."""
    out: list[str] = []
    for raw in text.split(","):
        part = raw.strip()
        if not part:
            continue
        if out and out[-1].startswith(f"{BATCH_RL}:") and _RL_PART.match(part):
            out[-1] = f"{out[-1]},{part}"
        else:
            out.append(part)
    return out


def parse_method(text: str) -> list[Method]:
    """The method(s) one name stands for (``batch-rl`` alone: the six of Table I).

    Raises:
        SpecError: an unknown name, or a malformed batch-RL variant.
    """
    from vpa.baselines.batch_rl import PAPER_VARIANTS, BatchRLVariant
    from vpa.plan.planner import PLANNERS

    name = text.strip()
    if name == BEST_ALIAS:
        name = BEST
    head, sep, select = name.partition(":")
    parts = head.split("+")
    if parts[0] == VPA and len(parts) > 1:  # vpa+PLANNER+final:hand -> vpa:hand
        rest = parts[1:]
        planner = rest.pop(0) if rest[0] in PLANNERS else ""
        final = rest == [FINAL]
        plain = f"{VPA}{sep}{select}"
        if (final or not rest) and plain in (VPA, VPA_HAND, VPA_FIRST):
            return [replace(m, name=name, final=final, planner=planner)
                    for m in parse_method(plain)]
    if name == VPA:
        return [Method(VPA, VPA, "auto")]
    if name == VPA_HAND:
        return [Method(VPA_HAND, VPA, "hand")]
    if name == VPA_FIRST:
        return [Method(VPA_FIRST, VPA, "first")]
    if name == INVERSE_ONLY:
        return [Method(INVERSE_ONLY, INVERSE_ONLY)]
    if name == BATCH_RL:
        return [Method(v.name, BATCH_RL) for v in PAPER_VARIANTS]
    if name.startswith(f"{BATCH_RL}:"):
        return [Method(BatchRLVariant.parse(name).name, BATCH_RL)]
    raise SpecError(f"unknown method {name!r}; methods are {list(PLAIN_METHODS)} (a vpa one "
                    f"with +{FINAL}, e.g. vpa+{FINAL}:hand, for the final approach, and with a "
                    f"planner first, e.g. vpa+graph+{FINAL}) and "
                    f"'{BATCH_RL}:STATE,REWARD,COUNT' (e.g. {BATCH_RL}:positions,real-r,2k) or "
                    f"'{BATCH_RL}' for the six rows of Table I")


def parse_methods(texts: str | list[str] | tuple[str, ...]) -> list[Method]:
    """Every method of a list (or comma-separated text), in order, without repeats.

    Raises:
        SpecError: an unknown or malformed name, or an empty list.
    """
    names = split_methods(texts) if isinstance(texts, str) else [
        n for t in texts for n in split_methods(t)]
    out: list[Method] = []
    for n in names:
        for m in parse_method(n):
            if m not in out:
                out.append(m)
    if not out:
        raise SpecError("no methods given; e.g. --methods vpa,inverse-only")
    return out


def outcome_label(method: str, select: str, planner: str, domain: str,
                  final: bool = False) -> tuple[str, int]:
    """(row label, hand-selection candidate K or -1) of a logged execution.

    Args:
        method: ``facts.extra["method"]``.
        select: the act config's selection rule.
        planner: the act config's planner.
        domain: the task's domain.
        final: the act config's ``final_approach``.
    """
    if method != VPA:
        return method, -1
    candidate = -1
    if select.startswith("index:") and select[6:].isdigit():
        base, candidate = VPA_HAND, int(select[6:])
    elif select == "first":
        base = VPA_FIRST
    else:
        base = VPA
    default = paper_planner(domain)
    head, sep, tail = base.partition(":")
    if planner and default and planner != default:
        head += f"+{planner}"
    if final:
        head += f"+{FINAL}"
    return f"{head}{sep}{tail}", candidate


def paper_planner(domain: str) -> str:
    """The planner the paper used on ``domain`` ('' for a domain vpa does not know)."""
    from vpa import domains

    p = domains.find(domain)
    return p.paper_planner if p is not None else ""


def title(label: str) -> str:
    """A readable name of a row label."""
    from vpa.baselines.batch_rl import BatchRLVariant

    if label.startswith(f"{BATCH_RL}:"):
        try:
            return BatchRLVariant.parse(label).title
        except SpecError:
            return label
    head, _, select = label.partition(":")
    base, *parts = head.split("+")
    names = {VPA: "VPA", INVERSE_ONLY: "Inverse model only"}
    out = names.get(base, base)
    for part in parts:
        out += " + final approach" if part == FINAL else f" [{part}]"
    if select == "hand":
        out += " (hand-selected)"
    elif select == "first":
        out += " (first plan)"
    elif base == VPA:
        out += " (autoselected plan)"
    return out
