"""`python -m ridelab`: the command line."""

from ridelab.cli import main

main()
