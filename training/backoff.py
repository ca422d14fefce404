"""MPC back-offs chosen on training prices.

    python training/backoff.py --help

The code is training.studies.backoff (this file only runs it).
"""
from training.studies.backoff import main

if __name__ == "__main__":
    main()
