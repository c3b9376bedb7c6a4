//! Sensor data types.
