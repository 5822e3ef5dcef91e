"""Names of the project's vendor annotations in a model description: what the FMUs write
and the master reads (this module imports nothing, so the master's import of it is free).

The choices of a choice parameter (:func:`fmu_slave.variables.choice_parameter`) are one
``Tool`` element (FMI 2.0 allows one child element per tool)::

    <Tool name="ipbsmc-aero2.choices">
      <Choices>
        <Variable name="method">
          <Item name="rate_channels" value="1"/> ...
"""
CHOICES_TOOL = "ipbsmc-aero2.choices"
"""The ``Tool`` whose annotation names the codes of every choice parameter."""
