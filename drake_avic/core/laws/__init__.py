"""core/laws"""
