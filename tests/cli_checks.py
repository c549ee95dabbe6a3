"""Shared checks of the command line: an error is one line on stderr and exit 2."""
import pytest


def one_error_line(capsys, main, argv) -> str:
    """Run `main(argv)`, assert it exits 2 with exactly one stderr line "error: ...", return it."""
    capsys.readouterr()  # drop what earlier calls printed
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:"), err
    return err[0]
