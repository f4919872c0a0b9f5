"""rtdst.lab"""
