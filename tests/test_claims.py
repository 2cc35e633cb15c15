"""The per-claim verdicts: fixed rules over measured incidences, and the lines `swarmrt paper` prints."""

from __future__ import annotations

import pytest

from swarmrt.lab.claims import Cell, Verdict, judge, render, summary_line


def cells(source: str, design: str, sim: tuple[int, int], phys: tuple[int, int], unit: str = "runs") -> list[Cell]:
    return [
        Cell(source, design, "simulation", sim[0], sim[1], unit),
        Cell(source, design, "physical", phys[0], phys[1], unit),
    ]


# what main measured: the abstract campaign (200 runs a cell) and the world campaign (60 runs a cell)
MEASURED = [
    *cells("checker", "flawed", (1, 1), (1, 1), "k"),
    *cells("checker", "corrected", (0, 1), (0, 1), "k"),
    *cells("abstract", "flawed", (86, 200), (40, 200)),
    *cells("abstract", "corrected", (0, 200), (0, 200)),
    *cells("world", "flawed", (4, 60), (0, 60)),
]


def by_claim(cs: list[Cell]) -> dict[int, Verdict]:
    return {v.claim: v.verdict for v in judge(cs)}


def test_what_main_measured() -> None:
    verdicts = judge(MEASURED)
    assert [v.verdict for v in verdicts] == [Verdict.HOLDS, Verdict.FAILS, Verdict.HOLDS]
    one, two, three = verdicts
    assert one.showing == ("abstract",)
    assert one.silent == ("world",)
    assert one.predicting == ("checker",)
    assert two.contradicting == ("abstract",)
    assert two.silent == ("world",)
    assert three.showing == ("abstract",)
    assert three.predicting == ("checker",)


def test_claim_2_needs_intervals_that_do_not_overlap() -> None:
    assert by_claim(cells("world", "flawed", (5, 100), (30, 100)))[2] is Verdict.HOLDS
    assert by_claim(cells("world", "flawed", (30, 100), (5, 100)))[2] is Verdict.FAILS
    assert by_claim(cells("world", "flawed", (10, 100), (14, 100)))[2] is Verdict.NOT_SHOWN


def test_one_contradiction_outweighs_any_support() -> None:
    cs = [*cells("model", "flawed", (10, 1000), (300, 1000)), *cells("world", "flawed", (30, 100), (5, 100))]
    (two,) = [v for v in judge(cs) if v.claim == 2]
    assert two.verdict is Verdict.FAILS
    assert two.predicting == ("model",)
    assert two.contradicting == ("world",)


def test_a_prediction_alone_never_makes_a_claim_hold() -> None:
    cs = [*cells("model", "flawed", (10, 1000), (300, 1000)), *cells("world", "flawed", (1, 40), (2, 40))]
    verdicts = {v.claim: v for v in judge(cs)}
    assert verdicts[2].verdict is Verdict.NOT_SHOWN
    assert verdicts[2].predicting == ("model",)
    assert judge(cells("checker", "flawed", (1, 1), (1, 1), "k"))[0].verdict is Verdict.NOT_SHOWN


def test_zero_is_not_shown_for_claim_1_and_a_hit_refutes_claim_3() -> None:
    verdicts = by_claim([*cells("live", "flawed", (0, 4), (0, 4)), *cells("live", "corrected", (1, 4), (0, 4))])
    assert verdicts == {1: Verdict.NOT_SHOWN, 2: Verdict.NOT_SHOWN, 3: Verdict.FAILS}


def test_a_source_with_one_substrate_only_is_not_evidence() -> None:
    verdicts = judge([Cell("world", "flawed", "simulation", 3, 10)])
    assert all(v.verdict is Verdict.NOT_SHOWN and not v.sources for v in verdicts)


def test_cells_are_checked() -> None:
    with pytest.raises(ValueError, match="hits"):
        Cell("world", "flawed", "simulation", 5, 4)
    with pytest.raises(ValueError, match="design"):
        Cell("world", "broken", "simulation", 0, 4)


def test_the_printed_lines() -> None:
    lines = render(judge(MEASURED))
    assert lines[0] == (
        "claim 1, the flawed design reaches illegal meta-states on both substrates: holds "
        "(shown by: abstract; not shown by: world; predicted by: checker)"
    )
    assert lines[1] == (
        "   checker    predicts holds         "
        "every interleaving, so every substrate's timing: an illegal meta-state is reachable"
    )
    assert "   abstract   measured holds         simulation 86/200 runs (43.0 %, CI 36.3-49.9 %); physical" in lines[2]
    assert lines[3].startswith("   world      measured not shown     simulation 4/60 runs (6.7 %, CI 2.6-15.9 %); phys")
    two = next(i for i, line in enumerate(lines) if line.startswith("claim 2"))
    assert lines[two] == (
        "claim 2, it does so more often on the physical substrate than in simulation: does not hold "
        "(contradicted by: abstract)"
    )
    assert summary_line(judge(MEASURED)) == "claims 1 and 3 as in the paper; claim 2 not as in the paper"


def test_as_in_the_paper_is_never_said_of_a_claim_that_does_not_hold() -> None:
    for sim, phys in [((86, 200), (40, 200)), ((40, 200), (86, 200)), ((0, 50), (0, 50))]:
        verdicts = judge([*cells("abstract", "flawed", sim, phys), *cells("abstract", "corrected", (2, 50), (0, 50))])
        line = summary_line(verdicts)
        for v in verdicts:
            if v.verdict is not Verdict.HOLDS:
                assert f"claim {v.claim} as in the paper" not in line
                assert not any(f"claims {a} and {v.claim} as" in line for a in "123")


def test_swarmrt_paper_prints_both_readings(capsys: pytest.CaptureFixture[str]) -> None:
    from swarmrt.lab.paper_evidence import print_claims

    per_object = [*cells("abstract/object", "flawed", (60, 200), (120, 200))]
    verdicts = print_claims([*MEASURED, *per_object])
    out = capsys.readouterr().out.splitlines()
    assert [v.verdict for v in verdicts] == [Verdict.HOLDS, Verdict.FAILS, Verdict.HOLDS]
    assert "claims: claims 1 and 3 as in the paper; claim 2 not as in the paper" in out
    second = out.index("   finders for one object, at once or one after the other")
    rest = out[second + 1 :]
    assert rest[0].startswith("   claim 1, the flawed design reaches illegal meta-states on both substrates: holds")
    two = next(line for line in rest if line.startswith("   claim 2"))
    assert two.endswith("than in simulation: holds (shown by: abstract)")
    assert not any(line.startswith("   claim 3") for line in rest)
