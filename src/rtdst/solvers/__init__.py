"""rtdst.solvers"""
