"""core/events"""
