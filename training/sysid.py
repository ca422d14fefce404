"""System identification of the Koopman surrogate (SPEC 4, 5).

    python training/sysid.py --help

The code is training.identification.sysid (this file only runs it).
"""
from training.identification.sysid import main

if __name__ == "__main__":
    main()
