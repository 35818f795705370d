"""flightstack/control"""
