"""Example user domains (``examples.four_door_tiger:FourDoorTiger``); see docs/domains.md."""
