"""The live study server of the tests (``choiceset.study._simulate.start_server``)."""

from choiceset.study._simulate import LiveServer, free_port, start_server

__all__ = ["LiveServer", "free_port", "start_server"]
