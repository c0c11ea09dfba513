"""The read side: what the store says about a gear set, a population, a model version.

Between the stages and their users: the command line and the dashboard both read
through here, and neither builds SQL or recomputes what a stage stored.
"""
