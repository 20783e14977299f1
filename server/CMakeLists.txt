# server/: the coordinator (mtcoord). Subfolders are added as they exist.
foreach(dir sweep store lease artifacts service console cli)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
