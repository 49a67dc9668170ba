from setuptools import find_packages, setup

package_name = 'delta_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'delta_control': ['py.typed', 'config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['delta_control/config/trajectory_node.yaml',
                                               'delta_control/config/controller_node.yaml']),
    ],
    # Only the non-ROS Python dependencies: rclpy and the message packages come from a
    # ROS 2 Jazzy install (system or the venv's wheels), never from this metadata.
    install_requires=['numpy', 'scipy', 'osqp'],
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='delta maintainers',
    maintainer_email='maintainers@delta-robot.invalid',
    description='Trajectories and joint controllers (PID, PD+gravity, computed torque, MPC) for Delta robots.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'delta_trajectory_node = delta_control.nodes.trajectory_node:main',
            'delta_controller_node = delta_control.nodes.controller_node:main',
        ],
        # the plant node / hardware bridge closes the loop with this (pluginlib-style: delta_sim
        # does not depend on delta_control)
        'delta.control_loops': [
            'default = delta_control.loop:make_control_loop',
        ],
    },
)
