"""The project's one place that reads and writes LeRobot datasets beside LeRobot's own API.

`writing` (and `reading` beside it): what every dataset the project writes gets on top of LeRobot's writer
(back-pressure on the streaming encoder, true RGB statistics, the dataset card, a quiet merge).
Importing this package imports nothing heavy.
"""
