"""protocol: the wire contract shared by sitl, flightstack and ground (design.md sections 1-3).

In the order data flows:
    ids        ports, system/component ids, PX4 modes, sim-link scalings and rates
    frames     NWU/FLU <-> NED/FRD conversions (the only module that converts)
    mav        the one pymavlink import, fixing MAVLink 2 and the private dialect
    dialect/   aerial_manipulator.xml (includes common.xml); generated/ is built from it by
               scripts/gen_dialect.py and never edited by hand
    simlink    SimSensorFrame / SimActuatorFrame, the values that cross the sim link
    codec      fast MAVLink 2 packing/parsing of the hot sim-link messages (byte-identical to pymavlink),
               the streaming FrameParser, sensor/actuator frame encode/decode
    links      open_link(url) for tcpin:, tcp:, udpin:, udpout:, zenoh:
    tlog       .tlog writing
"""
