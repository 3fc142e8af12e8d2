"""Robot descriptions shipped with softtip-pin (installed as ``softtip_pin.urdf``)."""
