"""Sweeps of seeds and configurations on Ray (docs/sweeps.md).

    python training/sweep.py --help

The code is training.studies.sweep (this file only runs it).
"""
from training.studies.sweep import main

if __name__ == "__main__":
    main()
