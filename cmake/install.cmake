# Install rules and the CMake package: find_package(rangeguard [COMPONENTS robot]) gives
# rangeguard::rangeguard (core, Eigen only) and, when the robot layer was built, rangeguard::robot.
# Not used by the Python build (scikit-build-core installs only the extension).
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
set(RANGEGUARD_INSTALL_CMAKEDIR "${CMAKE_INSTALL_LIBDIR}/cmake/rangeguard")

target_include_directories(rangeguard PUBLIC $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
if(NOT TARGET rangeguard::rangeguard)
  add_library(rangeguard::rangeguard ALIAS rangeguard)
endif()
install(TARGETS rangeguard EXPORT rangeguardTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/rangeguard DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        FILES_MATCHING PATTERN "*.hpp" PATTERN "robot" EXCLUDE)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/generated/rangeguard/version.hpp"
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/rangeguard)
install(EXPORT rangeguardTargets NAMESPACE rangeguard:: DESTINATION ${RANGEGUARD_INSTALL_CMAKEDIR})

if(TARGET rangeguard_robot)
  set_target_properties(rangeguard_robot PROPERTIES EXPORT_NAME robot)
  install(TARGETS rangeguard_robot EXPORT rangeguardRobotTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
  install(DIRECTORY include/rangeguard/robot DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/rangeguard FILES_MATCHING PATTERN "*.hpp")
  install(EXPORT rangeguardRobotTargets NAMESPACE rangeguard:: DESTINATION ${RANGEGUARD_INSTALL_CMAKEDIR})
endif()

configure_package_config_file(cmake/rangeguardConfig.cmake.in "${CMAKE_CURRENT_BINARY_DIR}/rangeguardConfig.cmake"
                              INSTALL_DESTINATION ${RANGEGUARD_INSTALL_CMAKEDIR})
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/rangeguardConfigVersion.cmake"
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/rangeguardConfig.cmake" "${CMAKE_CURRENT_BINARY_DIR}/rangeguardConfigVersion.cmake"
        DESTINATION ${RANGEGUARD_INSTALL_CMAKEDIR})

# Test: install into the build tree, then configure, build and run tests/cmake_package against it.
if(RANGEGUARD_BUILD_TESTS AND TARGET rangeguard_robot)
  set(_rg_pkg_prefix "${CMAKE_CURRENT_BINARY_DIR}/cmake_package_install")
  add_test(NAME cmake_package
           COMMAND ${CMAKE_COMMAND}
             -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR} -DBINARY_DIR=${CMAKE_CURRENT_BINARY_DIR}
             -DPREFIX=${_rg_pkg_prefix} "-DDEPENDENCY_PREFIX_PATH=${CMAKE_PREFIX_PATH}"
             -DGENERATOR=${CMAKE_GENERATOR} -DPYBULLET_DATA=${RANGEGUARD_PYBULLET_DATA}
             -P ${CMAKE_CURRENT_SOURCE_DIR}/tests/cmake_package/run.cmake)
  set_tests_properties(cmake_package PROPERTIES TIMEOUT 600)
endif()
