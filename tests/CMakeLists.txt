# tests/: suites that span components (foundation checks, end-to-end,
# reliability). Unit tests live beside the code they test.
foreach(dir foundation e2e reliability deploy docs)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
