"""SHAC fine-tuning of the Koopman-SI model inside the eNMPC policy (SPEC 7).

    python training/shac.py --help

The code is training.agents.shac (this file only runs it).
"""
from training.agents.shac import main

if __name__ == "__main__":
    main()
