"""rtdst.realtime"""
