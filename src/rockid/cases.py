"""Built-in cases: models with known coefficients and the records they give.

``delta80`` is the paper's synthetic 80-deg delta wing, Eq. (33):
chi'' = -26.6667 chi + 0.76485 chidot - 2.92173 chidot|chi|.
The paper gives no initial condition or record length; rockid's default is
x0 = 0.1 rad, v0 = 0, 30 s (a record that grows into the limit cycle).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import InputError
from .model import RollModel
from .records import RollRecord

__all__ = ["Case", "CASES", "get_case", "simulate"]


@dataclass(frozen=True)
class Case:
    name: str
    model: RollModel
    x0: float = 0.1
    v0: float = 0.0
    dt: float = 0.01
    t_end: float = 30.0
    description: str = ""
    reference: dict = field(default_factory=dict)


CASES: dict[str, Case] = {
    "delta80": Case(
        "delta80",
        RollModel("chi,chidot,chidot*|chi|", [-26.6667, 0.76485, -2.92173]),
        description="80-deg delta wing, Tan & Lan Eq. (33)",
    ),
}


def get_case(name: str) -> Case:
    try:
        return CASES[name]
    except KeyError:
        raise InputError(f"unknown case '{name}'; built-in cases: {', '.join(CASES)}") from None


def simulate(case: str | RollModel = "delta80", dt: float | None = None,
             t_end: float | None = None, x0: float | None = None, v0: float | None = None,
             noise_std: float = 0.0, seed: int | None = 0) -> RollRecord:
    """A record of a built-in case (or of a RollModel), with optional white noise on chi."""
    c = Case("custom", case) if isinstance(case, RollModel) else get_case(case)
    rec = c.model.simulate(t_end=c.t_end if t_end is None else t_end,
                           dt=c.dt if dt is None else dt,
                           x0=c.x0 if x0 is None else x0, v0=c.v0 if v0 is None else v0,
                           noise_std=noise_std, seed=seed)
    rec.metadata["case"] = c.name
    return rec
