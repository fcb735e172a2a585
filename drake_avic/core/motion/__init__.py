"""core/motion"""
