"""The sim service: a simulated drive in real time, published as the vehicle's sensors would."""
