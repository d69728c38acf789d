"""The costs the stepwise search compares: a model's half cost on a set of blocks, the blocks a set of effects is
judged on, the null copies' costs and the residual ratio of the unexplained test."""
from __future__ import annotations

from .stepwise import effect_blocks, vec


def union_blocks(names, cat) -> tuple[str, ...]:
    """The blocks the effects *names* are judged on together."""
    return tuple(sorted({b for n in names for b in effect_blocks(cat[n])}))


def all_blocks(search) -> tuple[str, ...]:
    """Every block of the nominal model's residuals (of every case)."""
    return tuple(sorted({b for bb in search.base_blocks for b in bb}))


def required_by(search, names) -> set[str]:
    """The effects that one of *names* requires (they go with it, never alone)."""
    return {r for n in names for r in search.cat[n].requires}


def half_cost(blocks_per_case, blocks) -> float:
    """0.5 |r|^2 of the named blocks of every case."""
    r = vec(blocks_per_case, blocks)
    return 0.5 * float(r @ r)


def param_index(search, names) -> dict[str, list[int]]:
    """Each effect's positions in the joint parameter vector of *names*."""
    out, k = {}, 0
    for n in names:
        out[n] = list(range(k, k + len(search.cat[n].params)))
        k += len(out[n])
    return out


def null_costs(search, blocks_all) -> list[float]:
    """The null copies' half costs on *blocks_all*."""
    return [0.5 * float(e @ e) for e in search.null_vecs(blocks_all)]


def residual_ratio(search, st, blocks_all) -> float:
    """The model's cost on all blocks over the largest of the null copies' (the unexplained test)."""
    c_null = null_costs(search, blocks_all)
    return half_cost(st.blocks, blocks_all) / max(c_null) if c_null else 0.0
