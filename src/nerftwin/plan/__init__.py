"""Robot plans from a field: contact waypoints (003 §3.4) and structured capture poses (002 §3)."""
