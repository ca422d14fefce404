"""A controller on the test episode (SPEC 8).

    python training/evaluate.py --help

The code is training.evaluation.evaluate (this file only runs it).
"""
from training.evaluation.evaluate import main

if __name__ == "__main__":
    main()
