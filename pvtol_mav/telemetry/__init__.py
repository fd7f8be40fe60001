"""Layer 4: telemetry and commands over MQTT (aiomqtt), never in the control path."""
