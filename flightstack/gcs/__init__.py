"""flightstack/gcs"""
