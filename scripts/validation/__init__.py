"""The validation studies of scripts/validate.py, one module each (laid out like PySPH's automan
problems): every study names its runs for a plan and turns them into one section of the report."""
