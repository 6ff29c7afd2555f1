"""crowdfv.bench.accuracy: the speed-accuracy trade (``crowdfv bench accuracy``)."""


def test_bench_accuracy_command_writes_csv_and_png(tmp_path, capsys):
    from crowdfv.bench.accuracy import ACCURACY_COLUMNS
    from crowdfv.cli import main

    assert main(["bench", "accuracy", "--quick", "--scene", "annulus", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "preset" in out and "fast" in out and "accurate" in out
    lines = (tmp_path / "accuracy.csv").read_text().splitlines()
    assert lines[0].split(",") == list(ACCURACY_COLUMNS)
    assert len(lines) == 1 + 3 * 2 * 3  # schemes x resolutions x cfls
    assert any(line.endswith("True") for line in lines[1:])
    png = (tmp_path / "accuracy.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
