# worker/: datasets (data/), the LibTorch training core (model/, algos/,
# train/, eval/) and the mtworker process. Subfolders are added as they exist.
foreach(dir data model algos train eval cli process)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
