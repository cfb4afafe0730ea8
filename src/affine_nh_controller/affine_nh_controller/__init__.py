"""Adaptive motion/force controller node and reference trajectory node."""
