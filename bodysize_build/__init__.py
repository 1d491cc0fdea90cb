"""Build tools of bodysize (never shipped, never imported by ``bodysize_addon`` at import time).

Population synthesis from MakeHuman, fitting MakeHuman weights to ANSUR II
people, evaluation on the held-out real people.
"""
