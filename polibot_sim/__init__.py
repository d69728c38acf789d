"""polibot_sim: an open digital twin of POLIBOT, the tracked vineyard robot of the Politecnico di Bari."""
__version__ = "0.1.0"
