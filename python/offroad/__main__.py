"""`python -m offroad`: the same command line as `offroad`."""

from offroad.cli import main

main()
