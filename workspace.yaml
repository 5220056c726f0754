load_from:
  - python_module:
      module_name: mobipi_pipeline.definitions
      location_name: mobipi_pipeline
