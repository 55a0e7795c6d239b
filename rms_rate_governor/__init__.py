"""Payload rate governor for zero-g manipulators (Ross and McDermott)."""
