"""The goal language: a conjunction of relations, each true or false, over named objects.

    left(cup, mustard) & inside(apple, bowl) & !contact(orange, table)
    boundary(*, table)            # every movable object (the * side never names an environment segment)

Objects are named as the caller's ``names`` map says (scene object names mapped through the tracker, or
tracker IDs written as ``#3``). Errors point at the offending part with a caret.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

from rdmemory.vocabulary import RELATIONS

OPPOSITE = {"left": "right", "right": "left", "front": "behind", "behind": "front", "above": "below",
            "below": "above"}
SYMMETRIC = ("contact",)


class GoalError(ValueError):
    """A goal that cannot be parsed or cannot hold; the message shows where."""


@dataclass(frozen=True)
class Literal:
    relation: str
    a: int  # object ID (the caller's, e.g. tracker ID)
    b: int
    value: bool

    @property
    def relation_index(self) -> int:
        return RELATIONS.index(self.relation)

    def __str__(self) -> str:
        return f"{'' if self.value else '!'}{self.relation}(#{self.a}, #{self.b})"


@dataclass(frozen=True)
class Goal:
    text: str
    literals: tuple[Literal, ...]

    def objects(self) -> set[int]:
        return {o for lit in self.literals for o in (lit.a, lit.b)}


# Possessive whitespace (*+): a failed match must not retry every split of a long run of spaces. ASCII only: a
# full-width digit or letter is not a name.
_LITERAL = re.compile(r"\s*+(!?)\s*+([A-Za-z_]\w*+)\s*+\(\s*+([^,()\s]++)\s*+,\s*+([^,()\s]++)\s*+\)\s*+",
                      re.ASCII)
MAX_GOAL_LENGTH = 10_000  # characters


def _fail(text: str, pos: int, msg: str) -> GoalError:
    return GoalError(f"{msg}\n  {text}\n  {' ' * pos}^")


# A literal's parts in order, each (pattern, what is missing where it does not match): the first one that fails is
# where the caret goes.
_PARTS = ((r"\s*+!?\s*+", ""), (r"[A-Za-z_]\w*+", "a relation name"), (r"\s*+\(", "'('"),
          (r"\s*+[^,()\s]++", "an object"), (r"\s*+,", "','"), (r"\s*+[^,()\s]++", "an object"), (r"\s*+\)", "')'"))


def _broken_literal(text: str, pos: int) -> GoalError:
    """Where the literal starting at ``pos`` stops reading as ``rel(a, b)``, and what it lacks there."""
    for pattern, missing in _PARTS:
        m = re.compile(pattern, re.ASCII).match(text, pos)
        if not m:
            at = len(text) - len(text[pos:].lstrip())
            return _fail(text, at, f"expected {missing}, as in left(a, b) or !contact(a, b)")
        pos = m.end()
    return _fail(text, pos, "expected a relation like left(a, b) or !contact(a, b)")


def parse_goal(text: str, names: dict[str, int], movable: set[int] | None = None) -> Goal:
    """Parse ``text`` with object ``names`` -> IDs; ``movable`` is what ``*`` stands for."""
    if len(text) > MAX_GOAL_LENGTH:
        raise GoalError(f"goal is {len(text)} characters long; at most {MAX_GOAL_LENGTH}")
    if not text.strip():
        raise GoalError("empty goal: write relations like left(a, b) & !inside(c, d)")
    lits: list[Literal] = []
    pos = 0
    while True:
        m = _LITERAL.match(text, pos)
        if not m:
            raise _broken_literal(text, pos)
        neg, rel, a, b = m.groups()
        if rel not in RELATIONS:
            close = difflib.get_close_matches(rel, RELATIONS, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; relations are {', '.join(RELATIONS)}"
            raise _fail(text, m.start(2), f"unknown relation {rel!r}{hint}")
        ids_a = _resolve(text, m.start(3), a, names, movable)
        ids_b = _resolve(text, m.start(4), b, names, movable)
        for ia in ids_a:
            for ib in ids_b:
                if ia == ib:
                    if a == "*" or b == "*":
                        continue  # the * side skips the named object itself
                    raise _fail(text, m.start(3), f"{rel}({a}, {b}) relates an object to itself")
                if movable is not None and ia not in movable and ib not in movable:
                    raise _fail(text, m.start(2), f"{rel}({a}, {b}) relates two environment segments: nothing the "
                                "robot does can change it")
                lits.append(Literal(rel, ia, ib, not neg))
        pos = m.end()
        if pos == len(text):
            break
        if text[pos] != "&":
            raise _fail(text, pos, "expected '&' between relations")
        pos += 1
    _check_consistent(text, lits)
    return Goal(text, tuple(dict.fromkeys(lits)))


def _resolve(text: str, pos: int, token: str, names: dict[str, int], movable: set[int] | None) -> list[int]:
    if token == "*":
        if not movable:
            raise _fail(text, pos, "'*' needs the scene's movable objects, and there are none")
        return sorted(movable)
    if token.startswith("#") and token[1:].isascii() and token[1:].isdigit():
        tid = int(token[1:])
        if tid not in names.values():
            raise _fail(text, pos, f"unknown object ID {token}; known: {sorted(names.values())}")
        return [tid]
    if token not in names:
        close = difflib.get_close_matches(token, list(names), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else f"; known objects: {', '.join(sorted(names))}"
        raise _fail(text, pos, f"unknown object {token!r}{hint}")
    return [names[token]]


def _check_consistent(text: str, lits: list[Literal]) -> None:
    """Refuse goals that cannot hold whatever the world does."""
    truth = {(lit.relation, lit.a, lit.b): lit for lit in lits}
    for lit in lits:
        if not lit.value:
            continue
        other = truth.get((lit.relation, lit.a, lit.b))
        if other is not None and not other.value:
            raise GoalError(f"goal contradicts itself: it asks for both {lit} and {other} in {text!r}")
        checks = []
        if lit.relation in OPPOSITE:
            checks += [(OPPOSITE[lit.relation], lit.a, lit.b), (lit.relation, lit.b, lit.a)]
        if lit.relation == "inside":
            checks.append(("inside", lit.b, lit.a))
        for key in checks:
            o = truth.get(key)
            if o is not None and o.value:
                raise GoalError(f"goal contradicts itself: {lit} and {o} cannot both hold ({text!r})")
        if lit.relation in SYMMETRIC:
            o = truth.get((lit.relation, lit.b, lit.a))
            if o is not None and not o.value:
                raise GoalError(f"goal contradicts itself: {lit} and {o} ({lit.relation} is symmetric)")
