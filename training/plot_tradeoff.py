"""Economic cost against violations, one point per run.

    python training/plot_tradeoff.py --help

The code is training.reporting.tradeoff (this file only runs it).
"""
from training.reporting.tradeoff import main

if __name__ == "__main__":
    main()
