"""core/estimators"""
