"""The command-line fuzzer (scripts/fuzz_cli.py) for a few hundred cases: no panic, abort,
hang or silent error. `python3 scripts/fuzz_cli.py --cases 5000` runs a longer campaign."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def load_fuzzer():
    spec = importlib.util.spec_from_file_location("fuzz_cli", ROOT / "scripts" / "fuzz_cli.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_random_command_lines_never_panic_abort_or_hang(ssac_bin, capsys):
    fuzz = load_fuzzer()
    status = fuzz.main(["--cases", "300", "--seed", "7", "--bin", str(ssac_bin), "--timeout", "60"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert "300 cases" in out and "ok 300" in out, out
