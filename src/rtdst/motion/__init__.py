"""rtdst.motion"""
