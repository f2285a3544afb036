"""FMI 3.0 arrays from pythonfmu's scalars: a run of variables named base[1], base[2], ..., base[k], with
consecutive value references and one type, causality and variability, and no other variable named base[i],
is the array `base` of FMI 3.0 (value reference: that of base[1]); other element names stay scalars (a
structured name may name an element, FMI 3.0 section 2.4.7.5.1). The model-description writer and the binary's
adapter both read it from here,
so the file and the binary never disagree on what an array is."""
from __future__ import annotations

import re
from collections.abc import Iterable

_ELEMENT = re.compile(r"^(?P<base>[^\[\]]+)\[(?P<index>[1-9][0-9]*)\]$")


def array_runs(variables: Iterable[tuple[int, str, tuple]]) -> dict[int, tuple[str, int]]:
    """{value reference of base[1]: (base, k)} of every array among (value reference, name, signature) rows,
    where the signature is what the elements must share (type, causality, variability)."""
    rows = sorted(variables)
    names = {name for _, name, _ in rows}
    elements: dict[str, int] = {}  # base: how many variables are named base[i]
    for _, name, _ in rows:
        if (match := _ELEMENT.match(name)) is not None:
            elements[match["base"]] = elements.get(match["base"], 0) + 1
    runs: dict[int, tuple[str, int]] = {}
    i = 0
    while i < len(rows):
        vr, name, signature = rows[i]
        match = _ELEMENT.match(name)
        if match is None or match["index"] != "1" or match["base"] in names:
            i += 1
            continue
        base, k = match["base"], 1
        while i + k < len(rows):
            next_vr, next_name, next_signature = rows[i + k]
            if next_vr != vr + k or next_name != f"{base}[{k + 1}]" or next_signature != signature:
                break
            k += 1
        if k == elements[base]:  # every element of the base in the run: else they stay scalars
            runs[vr] = (base, k)
        i += k
    return runs


def extents(variables: Iterable[tuple[int, str, tuple]]) -> tuple[int, ...]:
    """Per value reference 0..max: how many values an FMI 3.0 call moves for it (1 a scalar, k an array's
    head, 0 an array's later element or no variable): what the FMI 3.0 binary expands calls with."""
    rows = sorted(variables)
    if not rows:
        return ()
    table = [0] * (rows[-1][0] + 1)
    for vr, _, _ in rows:
        table[vr] = 1
    for head, (_, k) in array_runs(rows).items():
        table[head:head + k] = [k] + [0] * (k - 1)
    return tuple(table)
