# Environment families and the task registry are added by the Environments issue.
foreach(dir core lbf rware connector smax registry coverage cli)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
