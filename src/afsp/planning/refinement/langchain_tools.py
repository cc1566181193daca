"""LangChain adapters: the three refinement tools as ``StructuredTool``s, for a user's LangChain or LangGraph
agent. Needs the optional extra ``afsp[langchain]`` (``langchain-core``; ``langchain-openai`` for ChatOpenAI).

Each tool forwards to :meth:`ToolBox.call`, so a LangChain agent gets exactly the contracts and the error
answers of the built-in ``llm`` refiner::

    toolbox = ToolBox(load_scenario("refine-case"), parse_guide("right,keep,left"), memory=Memory.open())
    agent_tools = langchain_tools(toolbox)
    model = ChatOpenAI(model="deepseek-chat").bind_tools(agent_tools)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from afsp.planning.refinement.tools import TOOL_SCHEMAS, ToolBox

if TYPE_CHECKING:
    from langchain_core.tools import StructuredTool


def langchain_tools(toolbox: ToolBox) -> list[StructuredTool]:
    """SelectRefHyperparams, AStarPathGenerate and SaveScene bound to ``toolbox``."""
    try:
        from langchain_core.tools import StructuredTool
    except ImportError:
        raise ImportError("the LangChain adapters need the optional extra: pip install 'afsp[langchain]' "
                          "(langchain-core)") from None

    def make(name: str) -> StructuredTool:
        spec = TOOL_SCHEMAS[name]["function"]

        def run(**kwargs: Any) -> dict:
            return toolbox.call(name, {k: v for k, v in kwargs.items() if v is not None})

        # A JSON-schema dict as args_schema keeps one definition of each contract (tools.TOOL_SCHEMAS).
        return StructuredTool.from_function(func=run, name=name, description=spec["description"],
                                            args_schema=spec["parameters"], infer_schema=False)

    return [make(name) for name in TOOL_SCHEMAS]
