# client/: mtctl. Subfolders are added as they exist.
foreach(dir results report ctl)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
