"""PPO (Stable-Baselines3) for the Koopman-eNMPC policy (SPEC 7).

    python training/ppo.py --help

The code is training.agents.ppo (this file only runs it).
"""
from training.agents.ppo import main

if __name__ == "__main__":
    main()
