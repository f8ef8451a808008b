"""The SUMO host: libsumo by default, TraCI for sumo-gui."""
