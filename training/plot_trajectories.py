"""Several controllers' test-episode trajectories in one figure.

    python training/plot_trajectories.py --help

The code is training.evaluation.trajectories (this file only runs it).
"""
from training.evaluation.trajectories import main

if __name__ == "__main__":
    main()
