"""The MAVLink link: dialect set-up, frames (NED/FRD boundary), geodesy, the vehicle link,
fastlink, signing and telemetry logs."""
