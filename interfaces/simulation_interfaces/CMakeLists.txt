# simulation_interfaces 1.5.1 (ros-simulation/simulation_interfaces, tag 1.5.1 = the Jazzy release),
# Apache-2.0 (LICENSE). The .msg/.srv/.action files and package.xml are unchanged; this CMakeLists.txt
# is changed from upstream's so that it builds against the PyPI ROS wheels in a virtual environment
# (interfaces/build_simulation_interfaces.sh) and only generates what Python needs:
#  - the individual generators instead of rosidl_default_generators, and no C++ generators (the
#    C++ type supports are half of the compile time and nothing here uses them);
#  - the wheels' exported *__rosidl_generator_py targets name the include paths of the machine that
#    built them (/opt/python/cp311-cp311/...): they are pointed at this interpreter's instead;
#  - no linter tests.
cmake_minimum_required(VERSION 3.16)
project(simulation_interfaces)

find_package(ament_cmake REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
foreach(_dep builtin_interfaces std_msgs geometry_msgs action_msgs service_msgs unique_identifier_msgs)
  find_package(${_dep} REQUIRED)
  if(TARGET ${_dep}::${_dep}__rosidl_generator_py)
    set_target_properties(${_dep}::${_dep}__rosidl_generator_py PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()
find_package(rosidl_cmake REQUIRED)
find_package(rosidl_generator_type_description REQUIRED)
find_package(rosidl_generator_c REQUIRED)
find_package(rosidl_typesupport_fastrtps_c REQUIRED)
find_package(rosidl_typesupport_introspection_c REQUIRED)
find_package(rosidl_typesupport_c REQUIRED)
find_package(rosidl_generator_py REQUIRED)

file(GLOB msg_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg")
file(GLOB srv_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/srv/*.srv")
file(GLOB action_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/action/*.action")

# the dependencies' configs registered every generator they know of: keep the C and Python ones
set(_generators "")
foreach(_ext ${AMENT_EXTENSIONS_rosidl_generate_idl_interfaces})
  if(NOT _ext MATCHES "_cpp:")
    list(APPEND _generators "${_ext}")
  endif()
endforeach()
set(AMENT_EXTENSIONS_rosidl_generate_idl_interfaces ${_generators})

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  ${srv_files}
  ${action_files}
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
