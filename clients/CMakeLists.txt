# clients: qdslam::client (NavClient, for navigation software) and the command-line clients.
qdslam_module(client
  SOURCES nav_client.cpp
  PUBLIC_DEPS qdslam::transport)

qdslam_program(qdslam-echo SOURCES echo_main.cpp LIBS qdslam::client CLI11::CLI11 nlohmann_json::nlohmann_json)
qdslam_program(qdslam-record SOURCES record_main.cpp LIBS qdslam::client qdslam::io CLI11::CLI11)
qdslam_program(qdslam-ctl SOURCES ctl_main.cpp LIBS qdslam::client CLI11::CLI11)
qdslam_program(qdslam-nav-example SOURCES example/nav_example.cpp LIBS qdslam::client CLI11::CLI11)
install(FILES nav_client.hpp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/qdslam/clients)
