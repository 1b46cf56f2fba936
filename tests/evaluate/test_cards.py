"""The cards command: it writes every block from its dataset, leaves the prose alone, and
refuses a card it cannot write, naming the card and the block."""

import json
import pathlib

import pytest
from hand_built import many_runs, write_dataset

import drinsgen.evaluate.cards as cards_module
from drinsgen import DATA_VERSION, __version__
from drinsgen.evaluate.cards import CardError, main, update_card
from drinsgen.evaluate.metrics import compute_metrics
from drinsgen.io.data import open_dataset

ROOT = pathlib.Path(__file__).resolve().parents[2]
CARD = """# A card

Prose a person wrote, with no figure in it.

<!-- card: summary many -->
stale text
<!-- /card -->

More prose.

<!-- card: leaderboard many -->
<!-- /card -->
<!-- card: runs many -->
<!-- /card -->
<!-- card: generation many -->
<!-- /card -->
<!-- card: manifests paper -->
<!-- /card -->
"""


def test_every_block_is_written_from_its_dataset_and_the_prose_kept(tmp_path):
    write_dataset(tmp_path / "data" / "many", many_runs())
    card = tmp_path / "card.md"
    card.write_text(CARD)
    assert update_card(str(card), str(tmp_path / "data"), {}) == []
    text = card.read_text()
    assert "stale text" not in text
    assert text.startswith("# A card\n\nProse a person wrote, with no figure in it.\n") and "More prose." in text
    m = compute_metrics(open_dataset(str(tmp_path / "data" / "many")))
    # the provenance line of each dataset block, and the figures of the dataset itself
    assert text.count(f"drinsgen {__version__}, data version {DATA_VERSION}, config hash "
                      f"`{m['config_hash']}`") == 4
    assert f"correct diagnosis {m['n_correct']}/48" in text and "| detection rank | rank | detector |" in text
    assert "**Pairs that differ significantly**" in text and "With 48 positive windows" in text
    # what each size resolves, at this split's fault share (48 of 72 runs) and the sizes of
    # conf/size: δ = (z_0.975 + z_0.8) √(2 p (1 − p) / P), here by hand
    assert "| mini | 32 | 21 | 43.2 points | 25.9 points |" in text
    assert "| large | 2000 | 1333 | 5.4 points | 3.3 points |" in text
    assert text.count("\n| 71 | none |") == 1 and "| all | 72 |" in text  # one row per run; the shard total
    with open(ROOT / "datasets" / "manifests" / "paper-v1-test-mini.json") as f:
        digest = json.load(f)["content_digest"][:16]
    assert "| `paper-v1-test-mini` | 32 |" in text and digest in text
    again = text
    update_card(str(card), str(tmp_path / "data"), {})
    assert card.read_text() == again  # the same datasets give the same card


def test_a_card_that_cannot_be_written_is_refused_naming_the_block(tmp_path, capsys):
    card = tmp_path / "card.md"
    card.write_text(CARD)
    with pytest.raises(CardError, match=r"card.md: block 'summary many': .*many"):
        update_card(str(card), str(tmp_path / "nothing"), {})
    assert card.read_text() == CARD  # nothing written
    assert update_card(str(card), str(tmp_path / "nothing"), {}, skip_missing=True) == ["many"] * 4
    card.write_text("<!-- card: histogram many -->\n<!-- /card -->\n")
    assert main([str(card), "--datasets", str(tmp_path)]) == 1
    assert "block 'histogram many': expected '<kind> <dataset>', kind one of summary" in capsys.readouterr().err


def test_a_leaderboard_block_ranks_the_predictions_files_kept_with_its_dataset(tmp_path):
    """``DATASET/predictions/*.h5`` (what ``drinsgen-detect … output=`` writes there) are
    ranked beside the stored detectors: a detector that alarms on every run at the onset
    window's start is in the table and in the pairs."""
    import numpy as np

    from drinsgen.evaluate.predictions import write_predictions

    folder = tmp_path / "data" / "many"
    write_dataset(folder, many_runs())
    ds = open_dataset(str(folder))
    n = len(ds.labels["fault_sensor"])
    (folder / "predictions").mkdir()
    write_predictions(str(folder / "predictions" / "early.h5"), ds, np.ones(n, bool), np.full(n, -1),
                      np.full(n, 60.0), detector="early_everywhere")
    card = tmp_path / "card.md"
    card.write_text("<!-- card: leaderboard many -->\n<!-- /card -->\n")
    update_card(str(card), str(tmp_path / "data"), {})
    text = card.read_text()
    assert "| `early_everywhere` |" in text
    assert "`early_everywhere`" in text.split("Paired comparisons", 1)[1]


def test_only_the_kinds_asked_for_are_written(tmp_path, capsys, monkeypatch):
    """``--kinds generation`` rewrites the generation block without scoring the dataset and
    leaves every other block, stale text included, as it was; an unknown kind is refused
    naming the kinds."""
    write_dataset(tmp_path / "data" / "many", many_runs())
    card = tmp_path / "card.md"
    card.write_text(CARD)

    def no_scoring(*args, **kwargs):
        raise AssertionError("a generation block scored its dataset")

    monkeypatch.setattr(cards_module, "score_dataset", no_scoring)
    assert main([str(card), "--datasets", str(tmp_path / "data"), "--kinds", " generation, "]) == 0
    text = card.read_text()
    assert "stale text" in text and "<!-- card: leaderboard many -->\n<!-- /card -->" in text
    assert "| all | 72 |" in text and "| manifest |" not in text
    block = text[text.index("<!-- card: generation many -->"):]
    assert block.index("| shard | runs | generation (s) | size (MB) |") < block.index("<!-- /card -->")
    written = text
    with pytest.raises(SystemExit) as e:
        main([str(card), "--datasets", str(tmp_path / "data"), "--kinds", "generation,histogram"])
    assert e.value.code == 2
    assert "--kinds: histogram: the kinds are summary, leaderboard" in capsys.readouterr().err
    assert card.read_text() == written
