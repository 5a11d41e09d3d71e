"""The emulated Crazyflie's own face: CRTP services as crazyflie-firmware presents them, over cflib's udp:// wire.

One module per firmware service (link, platform, mem, param, log, commander, high_level, supervisor,
localization), ``vehicle`` ties them to the flight stack (firmware_model.crazyflie.simulator.Simulator) and
``server`` runs it against the wall clock on 127.0.0.1:19850+N, one CRTP packet per datagram.
Port, channel and command numbers and packet layouts are crazyflie-firmware's (src/modules/interface/
crtp.h and the service sources named in each module); nothing here imports cflib.
"""
