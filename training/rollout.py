"""Controllers on the training distribution.

    python training/rollout.py --help

The code is training.evaluation.rollout (this file only runs it).
"""
from training.evaluation.rollout import main

if __name__ == "__main__":
    main()
