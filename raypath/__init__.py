"""raypath: radio and optical-wireless propagation simulator."""
