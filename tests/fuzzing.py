"""What the fuzz tests of the loader and of the service share: JSON-like values of every awkward kind and the
way a change is applied to a nested document."""

from __future__ import annotations

from collections.abc import Sequence

from hypothesis import strategies as st


def json_like(extra: Sequence[str] = (), *, int_bound: int = 10**40, max_size: int = 4, max_leaves: int = 12):
    """Scalars (NaN and infinities, huge integers, text, booleans, null, the ``extra`` strings) nested in lists
    and dictionaries."""
    options = [st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-int_bound, max_value=int_bound),
               st.text(max_size=40), st.booleans(), st.none()]
    if extra:
        options.append(st.sampled_from(list(extra)))
    return st.recursive(st.one_of(options), lambda inner: st.lists(inner, max_size=max_size)
                        | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=max_leaves)


def set_at(data: dict, where: tuple, value: object) -> None:
    """Put ``value`` at the path ``where`` of ``data``, unless an earlier change replaced the part it leads to."""
    node = data
    try:
        for key in where[:-1]:
            node = node[key]
        node[where[-1]] = value
    except (KeyError, IndexError, TypeError):
        pass
