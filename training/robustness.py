"""Controllers on perturbed plants: the robustness grid (docs/robustness.md).

    python training/robustness.py --help

The code is training.studies.robustness (this file only runs it).
"""
from training.studies.robustness import main

if __name__ == "__main__":
    main()
