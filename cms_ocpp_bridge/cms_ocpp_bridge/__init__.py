"""CMS bridge: splits defender commands over EVCS clusters as OCPP 2.1 SetChargingProfile requests and models delay and uncertainty."""
