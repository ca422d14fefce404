"""Policy-gradient agreement of SHAC and PPO.

    python training/grad_analysis.py --help

The code is training.studies.grad_analysis (this file only runs it).
"""
from training.studies.grad_analysis import main

if __name__ == "__main__":
    main()
