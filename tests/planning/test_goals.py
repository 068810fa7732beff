import pytest

from rdmemory.planning.goals import GoalError, Literal, parse_goal

NAMES = {"table": 0, "shelf": 1, "cup": 2, "mustard": 3, "apple": 4, "bowl": 5, "orange": 6}
MOVABLE = {2, 3, 4, 5, 6}


def test_conjunction_with_negation():
    g = parse_goal("left(cup, mustard) & inside(apple, bowl) & !contact(orange, table)", NAMES, MOVABLE)
    assert g.literals == (Literal("left", 2, 3, True), Literal("inside", 4, 5, True),
                          Literal("contact", 6, 0, False))
    assert g.objects() == {0, 2, 3, 4, 5, 6}


def test_star_expands_to_movable_objects_and_ids_work():
    g = parse_goal("boundary(*, table)", NAMES, MOVABLE)
    assert [lit.a for lit in g.literals] == sorted(MOVABLE) and all(lit.b == 0 for lit in g.literals)
    g = parse_goal("left(#2, #3)", NAMES)
    assert g.literals == (Literal("left", 2, 3, True),)
    # The * side skips the named object.
    assert 5 not in [lit.a for lit in parse_goal("contact(*, bowl)", NAMES, MOVABLE).literals]


@pytest.mark.parametrize("text, msg", [
    ("", "empty goal"),
    ("left(cup mustard)", "expected ','"),
    ("left(cup, mustard", "expected '\\)'"),
    ("left(cup, mustard) | right(cup, apple)", "expected '&'"),
    ("lft(cup, mustard)", "did you mean 'left'"),
    ("left(cup, mustrd)", "did you mean 'mustard'"),
    ("left(cup, #42)", "unknown object ID #42"),
    ("left(cup, cup)", "to itself"),
    ("left(cup, mustard) & !left(cup, mustard)", "contradicts"),
    ("left(cup, mustard) & right(cup, mustard)", "contradicts"),
    ("left(cup, mustard) & left(mustard, cup)", "contradicts"),
    ("inside(apple, bowl) & inside(bowl, apple)", "contradicts"),
    ("contact(apple, bowl) & !contact(bowl, apple)", "symmetric"),
])
def test_bad_goals_point_at_the_problem(text, msg):
    with pytest.raises(GoalError, match=msg):
        parse_goal(text, NAMES, MOVABLE)


def test_a_broken_literal_has_its_caret_where_it_breaks():
    with pytest.raises(GoalError) as err:
        parse_goal("left(cup, mustard) & right(cup apple)", NAMES)
    lines = str(err.value).splitlines()
    assert lines[0].startswith("expected ','") and lines[-1].index("^") == lines[-2].index("apple")


def test_error_has_a_caret_under_the_offending_part():
    with pytest.raises(GoalError) as err:
        parse_goal("left(cup, mustard) & behnd(cup, apple)", NAMES)
    lines = str(err.value).splitlines()
    assert lines[-1].index("^") == lines[-2].index("behnd")
