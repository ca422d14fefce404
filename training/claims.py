"""The pre-registered confirmation's three claims, checked from its margin evaluations.

    python training/claims.py --help

The code is training.reporting.claims (this file only runs it).
"""
from training.reporting.claims import main

if __name__ == "__main__":
    main()
