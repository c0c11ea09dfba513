"""``python -m rackqc.cli``: the ``rackqc`` command, as the crash and kill tests start it."""

from rackqc.cli.app import main

main()
