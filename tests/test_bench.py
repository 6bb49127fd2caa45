"""The benchmark's command line runs end to end on small sizes and prints its table."""

from rl101.bench import main


def test_quick_benchmark_prints_one_table(capsys):
    assert main(["--quick", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if line.startswith("|")]
    assert any("rl101" in line for line in table)
    assert "S = 1000" in table[0]
    # every row has the same number of cells as the header (one aligned pipe table)
    assert len({line.count("|") for line in table}) == 1
    assert "total wall time" in out
