"""``python -m agents.clients``: :func:`agents.clients.compare.main`."""

from agents.clients.compare import main

main()
