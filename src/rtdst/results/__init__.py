"""rtdst.results"""
