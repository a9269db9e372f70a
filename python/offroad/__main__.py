"""`python -m offroad`: the same command line as `offroad`."""

from offroad.cli import app

app(prog_name="offroad")
