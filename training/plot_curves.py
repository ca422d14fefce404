"""Learning curves from TensorBoard logs.

    python training/plot_curves.py --help

The code is training.reporting.curves (this file only runs it).
"""
from training.reporting.curves import main

if __name__ == "__main__":
    main()
