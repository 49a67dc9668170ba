from setuptools import find_packages, setup

package_name = 'delta_bringup_scripts'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'delta_bringup_scripts': ['py.typed', 'view/delta_layout.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # Only the non-ROS Python dependencies: rclpy and the message packages come from a
    # ROS 2 Jazzy install (system or the venv's wheels), never from this metadata.
    install_requires=['numpy', 'PyYAML', 'mcap', 'lz4', 'rosbags'],
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='delta maintainers',
    maintainer_email='maintainers@delta-robot.invalid',
    description='The delta command line, bringup of the node suite, environment set-up for ROS 2 processes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'delta = delta_bringup_scripts.cli:main'
        ],
    },
)
