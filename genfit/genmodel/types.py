"""Static types of the language's values, as the checker infers them."""
from __future__ import annotations

from dataclasses import dataclass

from genfit.genmodel.units import NONE, dim_name


@dataclass(frozen=True)
class T:
    """A static type: kind in scalar/vec/box/transform/shape/str/bool/list; dim None = bare
    number; a list has n items of type elem."""

    kind: str
    n: int = 1
    dim: tuple[int, int] | None = NONE
    is_int: bool = False
    elem: "T | None" = None

    def describe(self) -> str:
        if self.kind == "scalar":
            return "an integer" if self.is_int else dim_name(self.dim)
        if self.kind == "vec":
            unit = dim_name(self.dim).removeprefix("a ").removeprefix("an ")
            return f"a vec{self.n}" + ("" if self.dim in (None, NONE) else f" of {unit}s")
        if self.kind == "box":
            return f"a {self.n}-d range"
        if self.kind == "list":
            inner = self.elem.describe() if self.elem else "values"
            return f"a list of {self.n} ({inner})"
        return {"transform": "a transform", "shape": "a shape", "str": "a string",
                "bool": "a boolean"}[self.kind]


SHAPE, TRANSFORM, BOOL = T("shape"), T("transform"), T("bool")


def same_dim(a, b) -> bool:
    return a is None or b is None or tuple(a) == tuple(b)


def mul_dim(a, b, sign=1):
    if a is None and b is None:
        return None
    a, b = a or NONE, b or NONE
    return (a[0] + sign * b[0], a[1] + sign * b[1])
